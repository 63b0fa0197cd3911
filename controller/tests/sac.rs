//! SAC on a small control task: it learns within a bounded budget, two runs with one seed are
//! identical, and a run resumed from a checkpoint equals the uninterrupted one.

#![allow(clippy::unwrap_used)]

use auc_controller::sac::point_mass::PointMass;
use auc_controller::sac::policy::Policy;
use auc_controller::sac::{ControlEnv, Sac, SacConfig, TrainerState, train};

fn config(seed: u64) -> SacConfig {
    SacConfig {
        hidden: vec![64, 64],
        batch_size: 64,
        buffer_capacity: 20_000,
        learning_starts: 400,
        learning_rate: 1e-3,
        seed,
        ..SacConfig::default()
    }
}

/// `steps` of training on a fresh point mass from a fresh trainer state, no checkpoints.
fn train_from_scratch(agent: &mut Sac, steps: u64) -> TrainerState {
    let mut state = TrainerState::default();
    train(
        agent,
        &mut PointMass::new(),
        &mut state,
        steps,
        &mut |_, _, _| Ok(()),
    )
    .unwrap();
    state
}

fn final_distance(agent: &mut Sac, episodes: u64) -> f64 {
    let mut env = PointMass::new();
    let mut total = 0.0;
    for k in 0..episodes {
        let mut obs = env.reset(10_000 + k).unwrap();
        loop {
            let step = env.step(&agent.act(&obs, true).unwrap()).unwrap();
            obs = step.observation;
            if step.truncated {
                break;
            }
        }
        total += env.distance();
    }
    total / episodes as f64
}

#[test]
fn sac_learns_to_bring_a_point_mass_to_the_target_within_a_bounded_budget() {
    let mut agent = Sac::new(4, 2, config(1)).unwrap();
    let before = final_distance(&mut agent, 20);
    train_from_scratch(&mut agent, 4_000);
    let after = final_distance(&mut agent, 20);
    assert!(
        after < 0.15,
        "mean final distance {after} (untrained {before})"
    );
    assert!(after < 0.3 * before);
}

fn run(seed: u64, steps: u64) -> (Vec<f32>, TrainerState) {
    let mut agent = Sac::new(4, 2, config(seed)).unwrap();
    let state = train_from_scratch(&mut agent, steps);
    (agent.parameters().unwrap(), state)
}

#[test]
fn two_runs_with_one_seed_are_identical_and_another_seed_differs() {
    let (a, _) = run(3, 800);
    let (b, _) = run(3, 800);
    assert!(a == b, "same seed, different parameters");
    let (c, _) = run(4, 800);
    assert!(a != c);
}

#[test]
fn a_run_resumed_from_a_checkpoint_equals_the_uninterrupted_run() {
    let dir = std::env::temp_dir().join(format!("auc-sac-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let total = 1_200;
    let (straight, straight_state) = run(5, total);

    // Interrupted: stop after the episode that crosses half-way, saving at that boundary.
    let mut agent = Sac::new(4, 2, config(5)).unwrap();
    let mut state = TrainerState::default();
    train(
        &mut agent,
        &mut PointMass::new(),
        &mut state,
        total / 2,
        &mut |_, agent, state| agent.save(&dir, serde_json::to_value(state).unwrap()),
    )
    .unwrap();
    drop(agent);

    let (mut resumed, extra) = Sac::load(&dir).unwrap();
    let mut state: TrainerState = serde_json::from_value(extra).unwrap();
    train(
        &mut resumed,
        &mut PointMass::new(),
        &mut state,
        total,
        &mut |_, _, _| Ok(()),
    )
    .unwrap();
    assert_eq!(state, straight_state);
    assert!(
        resumed.parameters().unwrap() == straight,
        "resumed run diverged from the uninterrupted one"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_sizes_are_refused() {
    assert!(Sac::new(0, 2, config(0)).is_err());
    let mut agent = Sac::new(4, 2, config(0)).unwrap();
    assert!(agent.act(&[0.0; 3], true).is_err());
    assert!(
        agent.update().is_err(),
        "no update before the buffer holds a batch"
    );
    assert!(Sac::load(std::path::Path::new("/nonexistent/checkpoint")).is_err());
}

#[test]
fn the_exported_policy_acts_as_the_agent_does_and_stays_put_while_training_goes_on() {
    let dir = std::env::temp_dir().join(format!("auc-sac-policy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut agent = Sac::new(4, 2, config(6)).unwrap();
    let mut state = TrainerState::default();
    let mut env = PointMass::new();
    train(&mut agent, &mut env, &mut state, 600, &mut |_, _, _| Ok(())).unwrap();
    let policy = agent.policy().unwrap();
    policy
        .save(&dir, serde_json::json!({"domain": "point-mass"}))
        .unwrap();
    assert!(Policy::exists(&dir));
    let (loaded, extra) = Policy::load(&dir).unwrap();
    assert_eq!(extra["domain"], "point-mass");
    assert_eq!(loaded.dims(), (4, 2));
    let probes: Vec<Vec<f64>> = (0..20).map(|k| env.reset(500 + k).unwrap()).collect();
    let before: Vec<Vec<f64>> = probes.iter().map(|o| agent.act(o, true).unwrap()).collect();
    for (o, a) in probes.iter().zip(&before) {
        assert_eq!(&policy.act(o).unwrap(), a);
        assert_eq!(&loaded.act(o).unwrap(), a);
    }
    // Training on changes the agent, not the exported policy.
    train(&mut agent, &mut env, &mut state, 1_200, &mut |_, _, _| {
        Ok(())
    })
    .unwrap();
    let after: Vec<Vec<f64>> = probes.iter().map(|o| agent.act(o, true).unwrap()).collect();
    assert_ne!(after, before);
    for (o, a) in probes.iter().zip(&before) {
        assert_eq!(&policy.act(o).unwrap(), a);
    }
    assert!(policy.act(&[0.0; 3]).is_err());
    assert!(policy.act(&[0.0, f64::NAN, 0.0, 0.0]).is_err());
    // A policy file that does not describe its actor is refused.
    let json = dir.join("policy.json");
    let text = std::fs::read_to_string(&json)
        .unwrap()
        .replace("\"act_dim\": 2", "\"act_dim\": 3");
    std::fs::write(&json, text).unwrap();
    let refused = Policy::load(&dir).unwrap_err().to_string();
    assert!(refused.contains("the actor maps"), "{refused}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_centred_actor_acts_0_deterministically_and_still_explores_and_a_forgotten_replay_is_empty() {
    let mut agent = Sac::new(6, 3, config(4)).unwrap();
    let mut env = PointMass::new();
    let obs = env.reset(3).unwrap();
    let mut obs6 = obs.clone();
    obs6.resize(6, 0.5);
    assert!(
        agent
            .act(&obs6, true)
            .unwrap()
            .iter()
            .any(|a| a.abs() > 1e-6)
    );
    agent.centre_actor().unwrap();
    for k in 0..5 {
        let o: Vec<f64> = (0..6).map(|i| (i * 7 + k) as f64 * 0.37 - 2.0).collect();
        assert_eq!(
            agent.act(&o, true).unwrap(),
            vec![0.0; 3],
            "observation {o:?}"
        );
    }
    // The spread is untouched: sampled actions are not all 0.
    let sampled = agent.act(&obs6, false).unwrap();
    assert!(sampled.iter().any(|a| a.abs() > 1e-3), "{sampled:?}");
    for _ in 0..10 {
        agent.observe(&obs6, &sampled, 1.0, &obs6, false);
    }
    assert_eq!(agent.buffer_len(), 10);
    agent.forget_replay();
    assert_eq!(agent.buffer_len(), 0);
}

/// The temperature after `steps` of training with its step size `rate` set at construction, or
/// set on a fresh agent afterwards (`late`).
fn temperature_after(rate: Option<f64>, late: bool, steps: u64) -> f64 {
    let mut agent = if late {
        let mut agent = Sac::new(4, 2, config(3)).unwrap();
        agent.set_alpha_learning_rate(rate).unwrap();
        agent
    } else {
        Sac::new(
            4,
            2,
            SacConfig {
                alpha_learning_rate: rate,
                ..config(3)
            },
        )
        .unwrap()
    };
    train_from_scratch(&mut agent, steps);
    agent.alpha().unwrap()
}

#[test]
fn the_temperature_steps_at_its_own_rate_set_at_construction_or_later_and_a_bad_rate_is_refused() {
    let steps = 700;
    let initial = config(3).initial_alpha;
    let shared = temperature_after(None, false, steps);
    let slow = temperature_after(Some(1e-5), false, steps);
    assert!(
        (slow - initial).abs() < 0.1 * (shared - initial).abs(),
        "α moved {initial} → {slow} at 1e-5, → {shared} at the networks' 1e-3"
    );
    assert_eq!(temperature_after(Some(1e-5), true, steps), slow);
    assert_eq!(temperature_after(Some(1e-3), false, steps), shared);

    let mut agent = Sac::new(4, 2, config(0)).unwrap();
    for bad in [0.0, -1e-4, f64::NAN] {
        let refused = agent
            .set_alpha_learning_rate(Some(bad))
            .unwrap_err()
            .to_string();
        assert!(refused.contains("sac.alpha_learning_rate"), "{refused}");
        let refused = Sac::new(
            4,
            2,
            SacConfig {
                alpha_learning_rate: Some(bad),
                ..config(0)
            },
        )
        .unwrap_err()
        .to_string();
        assert!(refused.contains("sac.alpha_learning_rate"), "{refused}");
    }
    assert_eq!(
        agent.config().alpha_learning_rate,
        None,
        "a refused rate changes nothing"
    );
}
