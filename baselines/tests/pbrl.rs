//! PEBBLE, SURF and MRN with an oracle teacher on the point mass: each ends better than it
//! started and near SAC trained on the true reward with the same steps; a run is reproducible
//! for a seed; bad input is refused.

#![allow(clippy::unwrap_used)]

use auc_baselines::{
    Method, MrnConfig, Pbrl, PbrlConfig, RewardConfig, Selection, SurfConfig, TeacherConfig,
};
use auc_controller::sac::point_mass::PointMass;
use auc_controller::sac::{Sac, SacConfig, TrainerState, train};

const STEPS: u64 = 4_000;

fn sac() -> SacConfig {
    SacConfig {
        hidden: vec![64, 64],
        batch_size: 64,
        buffer_capacity: 20_000,
        learning_starts: 400,
        learning_rate: 1e-3,
        ..SacConfig::default()
    }
}

fn config(method: Method, seed: u64) -> PbrlConfig {
    PbrlConfig {
        method,
        seed,
        seed_steps: 400,
        unsup_steps: 400,
        segment: 20,
        feedback_budget: 150,
        per_round: 25,
        interact: 500,
        selection: Selection::Disagreement,
        large_batch: 4,
        reward: RewardConfig {
            hidden: 64,
            learning_rate: 1e-3,
            ..RewardConfig::default()
        },
        surf: SurfConfig {
            window: 2,
            crop: 2,
            mu: 1,
            inv_label_ratio: 4,
            reward_update: 20,
            ..SurfConfig::default()
        },
        mrn: MrnConfig {
            meta_steps: 250,
            ..MrnConfig::default()
        },
        sac: sac(),
        teacher: TeacherConfig::oracle().unbiased(),
        ..PbrlConfig::default()
    }
}

/// Mean task return of 20 deterministic episodes on starts no training episode used.
fn score(agent: &mut Sac) -> f64 {
    auc_baselines::pbrl::evaluate(agent, &mut PointMass::new(), 20, 10_000)
        .unwrap()
        .true_return
}

/// SEED's SAC trained on the true reward for [`STEPS`], scored: trained once for every test
/// that compares with it (they run side by side; the others wait for the first's).
fn sac_on_the_true_reward() -> f64 {
    static SCORE: std::sync::OnceLock<f64> = std::sync::OnceLock::new();
    *SCORE.get_or_init(|| {
        let mut agent = Sac::new(
            4,
            2,
            SacConfig {
                seed: SEED,
                ..sac()
            },
        )
        .unwrap();
        train(
            &mut agent,
            &mut PointMass::new(),
            &mut TrainerState::default(),
            STEPS,
            &mut |_, _, _| Ok(()),
        )
        .unwrap();
        score(&mut agent)
    })
}

/// The seed of the learning tests.
const SEED: u64 = 7;

fn learns_from_an_oracle(method: Method) {
    let seed = SEED;
    let mut run = Pbrl::new(config(method, seed), 4, 2).unwrap();
    let before = score(run.agent());
    run.train(&mut PointMass::new(), STEPS, &mut |_, _| Ok(()))
        .unwrap();
    let after = score(run.agent());
    let reference = sac_on_the_true_reward();
    let progress = run.progress();
    assert_eq!(progress.queries, 150, "{progress:?}");
    assert!(progress.labelled > 0 && progress.labelled <= 150);
    if method == Method::Mrn {
        assert!(progress.meta_updates > 0, "{progress:?}");
    }
    // Returns are negative (−distance per step); the learned reward must close most of the gap
    // between the untrained policy and SAC on the true reward.
    let closed = (after - before) / (reference - before);
    assert!(
        closed > 0.7,
        "{method:?}: untrained {before:.2}, after {after:.2}, SAC on the true reward \
         {reference:.2} ({:.0} % of the gap closed); time {:?}",
        100.0 * closed,
        run.time_split()
    );
}

#[test]
fn pebble_learns_the_task_from_an_oracle_teacher() {
    learns_from_an_oracle(Method::Pebble);
}

#[test]
fn surf_learns_the_task_from_an_oracle_teacher() {
    learns_from_an_oracle(Method::Surf);
}

#[test]
fn mrn_learns_the_task_from_an_oracle_teacher() {
    learns_from_an_oracle(Method::Mrn);
}

#[test]
fn a_teacher_that_flips_every_label_drives_pebble_away_from_the_task() {
    // What the oracle teaches, reversed: the learned reward is the task's opposite, and the
    // policy ends worse than it started (it learns from the labels, not from the task).
    let mut config = config(Method::Pebble, SEED);
    config.teacher.eps_mistake = 1.0;
    let mut run = Pbrl::new(config, 4, 2).unwrap();
    let before = score(run.agent());
    run.train(&mut PointMass::new(), STEPS, &mut |_, _| Ok(()))
        .unwrap();
    let after = score(run.agent());
    assert!(
        after < before,
        "untrained {before:.2}, after learning from flipped labels {after:.2}"
    );
}

fn short_run(method: Method, seed: u64, steps: u64) -> (Pbrl, Vec<f32>) {
    let mut run = Pbrl::new(config(method, seed), 4, 2).unwrap();
    run.train(&mut PointMass::new(), steps, &mut |_, _| Ok(()))
        .unwrap();
    let parameters = run.agent().parameters().unwrap();
    (run, parameters)
}

#[test]
fn one_seed_gives_one_run_and_another_seed_another() {
    // Past the first feedback round (800) and two of MRN's bi-level updates (1000, 1250).
    let (a, pa) = short_run(Method::Mrn, 3, 1_300);
    let (b, pb) = short_run(Method::Mrn, 3, 1_300);
    assert!(a.progress().meta_updates >= 2, "{:?}", a.progress());
    assert_eq!(a.progress(), b.progress());
    assert_eq!(a.log(), b.log());
    assert!(pa == pb, "same seed, different agents");
    let (c, pc) = short_run(Method::Mrn, 4, 1_300);
    assert!(pa != pc);
    assert_ne!(a.log(), c.log());
}

#[test]
fn bad_settings_and_environments_are_refused() {
    let e = "ppo".parse::<Method>().unwrap_err();
    assert!(e.to_string().contains("unknown method \"ppo\""), "{e}");
    let mut bad = config(Method::Pebble, 0);
    bad.per_round = 0;
    let e = Pbrl::new(bad, 4, 2).unwrap_err();
    assert!(e.to_string().contains("per_round"), "{e}");
    let mut bad = config(Method::Surf, 0);
    bad.surf.crop = 20;
    assert!(
        Pbrl::new(bad, 4, 2)
            .unwrap_err()
            .to_string()
            .contains("surf.crop")
    );
    let mut run = Pbrl::new(config(Method::Pebble, 0), 5, 2).unwrap();
    let e = run
        .train(&mut PointMass::new(), 100, &mut |_, _| Ok(()))
        .unwrap_err();
    assert!(
        e.to_string().contains("observations: 5 expected, 4 given"),
        "{e}"
    );
}

#[test]
fn a_run_resumed_from_a_checkpoint_equals_the_uninterrupted_run() {
    let dir = std::env::temp_dir().join(format!("auc-pbrl-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for method in [Method::Mrn, Method::Surf] {
        let total = 1_300;
        let (straight, straight_parameters) = short_run(method, 5, total);

        // Interrupted after the episode that crosses step 900 (past the first feedback round),
        // saved at that boundary.
        let mut run = Pbrl::new(config(method, 5), 4, 2).unwrap();
        run.train(&mut PointMass::new(), 900, &mut |_, run| run.save(&dir))
            .unwrap();
        drop(run);
        let mut resumed = Pbrl::load(&dir).unwrap();
        assert!(resumed.progress().rounds >= 1);
        resumed
            .train(&mut PointMass::new(), total, &mut |_, _| Ok(()))
            .unwrap();
        assert_eq!(resumed.progress(), straight.progress(), "{method:?}");
        assert_eq!(resumed.log(), straight.log(), "{method:?}");
        assert!(
            resumed.agent().parameters().unwrap() == straight_parameters,
            "{method:?}: the resumed run diverged from the uninterrupted one"
        );
    }

    // A damaged checkpoint is refused with the file and the problem named.
    let json = dir.join("pbrl.json");
    let text = std::fs::read_to_string(&json).unwrap();
    std::fs::write(&json, text.replace("\"per_round\": 25", "\"per_round\": 0")).unwrap();
    let e = Pbrl::load(&dir).unwrap_err().to_string();
    assert!(e.contains("pbrl.json") && e.contains("per_round"), "{e}");
    // The first "queries" is the progress's (25 asked by step 900).
    let over = text.replacen("\"queries\": 25", "\"queries\": 151", 1);
    assert_ne!(over, text);
    std::fs::write(&json, over).unwrap();
    let e = Pbrl::load(&dir).unwrap_err().to_string();
    assert!(e.contains("151 queries asked"), "{e}");
    std::fs::write(&json, "{").unwrap();
    assert!(
        Pbrl::load(&dir)
            .unwrap_err()
            .to_string()
            .contains("pbrl.json")
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
