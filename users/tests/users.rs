//! Simulated users: targets that are smooth, inside their bands, correlated the way one person's
//! wishes are and fixed by the seed; a teacher that names PDPs at its rates and says the way to
//! the target, with B-Pref's irrationalities at theirs.

#![allow(clippy::unwrap_used)]

use auc_domains::drone_swarm as swarm;
use auc_ipc::PdpSpec;
use auc_ipc::message::{Direction, Preference};
use auc_users::{PartialTeacher, PartialTeacherConfig, TargetTrajectory, Wish};

const DURATION: f64 = 30.0;

/// A velocity PDP's wish: one mood, inside [0, 2].
const VELOCITY: Wish = Wish {
    band: (0.0, 2.0),
    mood1: 1.0,
    mood2: 0.0,
};

fn swarm_user(seed: u64) -> TargetTrajectory {
    let specs = swarm::specs(12);
    TargetTrajectory::generate(seed, &specs, &swarm::wish(&specs), DURATION).unwrap()
}

fn grid() -> Vec<f64> {
    (0..=600).map(|k| DURATION * k as f64 / 600.0).collect()
}

fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

#[test]
fn a_users_targets_stay_in_their_bands_move_smoothly_and_are_fixed_by_the_seed() {
    let specs = swarm::specs(12);
    let wishes = swarm::wish(&specs);
    for seed in 0..20 {
        let sut = swarm_user(seed);
        let rows: Vec<Vec<f64>> = grid().iter().map(|&t| sut.at(t)).collect();
        for row in &rows {
            for ((v, wish), spec) in row.iter().zip(&wishes).zip(&specs) {
                // Integer PDPs are rounded, so they may sit half a step past the band.
                let slack = if spec.integer { 0.5 } else { 0.0 };
                assert!(
                    *v >= wish.band.0 - slack && *v <= wish.band.1 + slack,
                    "{}: {v} outside {:?}",
                    spec.name,
                    wish.band
                );
                assert!(*v >= spec.low && *v <= spec.high);
                assert!(!spec.integer || *v == v.round());
            }
        }
        // Smooth: between grid points 0.05 s apart no continuous PDP moves by more than 3 % of
        // its range (a mood's steepest slope is a few times its amplitude per episode).
        for w in rows.windows(2) {
            for d in 0..3 {
                let span = specs[d].high - specs[d].low;
                assert!(
                    (w[1][d] - w[0][d]).abs() < 0.03 * span,
                    "seed {seed}, PDP {d} jumps"
                );
            }
        }
        assert_eq!(swarm_user(seed).at(7.3), sut.at(7.3));
    }
    assert_ne!(swarm_user(1).at(7.3), swarm_user(2).at(7.3));
}

#[test]
fn caution_widens_the_obstacle_threshold_and_tightens_the_swarm_together() {
    let mut correlations = Vec::new();
    for seed in 0..20 {
        let sut = swarm_user(seed);
        let rows: Vec<Vec<f64>> = grid().iter().map(|&t| sut.at(t)).collect();
        let column = |d: usize| rows.iter().map(|r| r[d]).collect::<Vec<_>>();
        correlations.push(pearson(
            &column(swarm::REPULSIVE_OBSTACLE),
            &column(swarm::ATTRACTIVE_CENTROID),
        ));
    }
    // One mood drives both with opposite signs: perfectly anti-correlated.
    assert!(correlations.iter().all(|&r| r < -0.99), "{correlations:?}");
}

#[test]
fn bad_wishes_are_refused_by_name() {
    let specs = swarm::specs(12);
    let mut wishes = swarm::wish(&specs);
    wishes[2].band = (0.0, 2.0);
    let error = TargetTrajectory::generate(0, &specs, &wishes, DURATION).unwrap_err();
    assert!(
        error.to_string().contains("repulsive obstacle threshold"),
        "{error}"
    );
    let error = TargetTrajectory::generate(0, &specs, &wishes[..2], DURATION).unwrap_err();
    assert!(error.to_string().contains("2 wishes for 4 PDPs"), "{error}");
    let one = [PdpSpec::bounded("forward velocity", (0.0, 8.0), 1.0, "m/s")];
    assert!(TargetTrajectory::generate(0, &one, &[VELOCITY], -1.0).is_err());
}

fn rational() -> PartialTeacherConfig {
    PartialTeacherConfig {
        interval: 1.0,
        name_probability: vec![1.0],
        tolerance: 0.02,
        mistake: 0.0,
        skip: 0.0,
        settle: 0.0,
    }
}

#[test]
fn a_teacher_that_waits_for_the_robot_to_settle_asks_nothing_before() {
    let config = PartialTeacherConfig {
        settle: 3.0,
        ..rational()
    };
    let mut sut = PartialTeacher::new(walker_user(2), config, 4).unwrap();
    for episode in 0..5 {
        sut.start_episode();
        let first = (0..1000)
            .map(|k| k as f64 * 0.025)
            .find(|&t| sut.observe(t, &[0.0]).is_some())
            .unwrap();
        assert!(first >= 3.0, "episode {episode}: first answer at {first}");
    }
    let bad = PartialTeacherConfig {
        settle: f64::NAN,
        ..rational()
    };
    assert!(PartialTeacher::new(walker_user(2), bad, 4).is_err());
}

fn walker_user(seed: u64) -> TargetTrajectory {
    let one = [PdpSpec::bounded("forward velocity", (0.0, 8.0), 1.0, "m/s")];
    TargetTrajectory::generate(seed, &one, &[VELOCITY], 25.0).unwrap()
}

#[test]
fn a_rational_teacher_points_toward_its_target_and_keeps_inside_the_tolerance() {
    let user = walker_user(3);
    let mut sut = PartialTeacher::new(user.clone(), rational(), 0).unwrap();
    let t = 5.0;
    let goal = user.at(t)[0];
    assert_eq!(
        sut.answer(t, &[goal - 0.5]),
        Some(vec![(0, Preference::Direction(Direction::Increase))])
    );
    assert_eq!(
        sut.answer(t, &[goal + 0.5]),
        Some(vec![(0, Preference::Direction(Direction::Decrease))])
    );
    // The tolerance is 2 % of the 8 m/s range: 0.16 m/s.
    assert_eq!(
        sut.answer(t, &[goal + 0.1]),
        Some(vec![(0, Preference::Direction(Direction::Keep))])
    );
    // Queries come 0.5 to 1.5 intervals apart (a person does not answer on a grid): watched
    // every 0.1 s, the gaps between answers lie in [0.5, 1.6] s and average about 1 s.
    let mut sut = PartialTeacher::new(user, rational(), 0).unwrap();
    let times: Vec<f64> = (0..2500)
        .map(|k| f64::from(k) * 0.1)
        .filter(|&t| sut.observe(t, &[0.0]).is_some())
        .collect();
    let gaps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    assert!(
        gaps.iter().all(|g| (0.5 - 1e-9..=1.6 + 1e-9).contains(g)),
        "{gaps:?}"
    );
    let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
    assert!((mean - 1.05).abs() < 0.1, "mean gap {mean}");
    assert!(gaps.iter().any(|g| (g - 1.0).abs() > 0.2), "not a grid");
}

#[test]
fn each_pdp_is_named_at_its_own_rate() {
    let config = PartialTeacherConfig {
        name_probability: vec![0.8, 0.5, 0.2, 0.05],
        skip: 0.0,
        mistake: 0.0,
        ..PartialTeacherConfig::default()
    };
    let mut sut = PartialTeacher::new(swarm_user(4), config, 11).unwrap();
    let mut named = [0u32; 4];
    let n: u32 = 4000;
    for k in 0..n {
        if let Some(said) = sut.answer(f64::from(k % 30), &[1.0, 0.7, 1.0, 4.0]) {
            for (i, _) in said {
                named[i] += 1;
            }
        }
    }
    for (i, p) in [0.8, 0.5, 0.2, 0.05].iter().enumerate() {
        let rate = f64::from(named[i]) / f64::from(n);
        // 4000 draws: the standard error is at most 0.008.
        assert!((rate - p).abs() < 0.03, "PDP {i}: {rate} against {p}");
    }
    let counts = sut.counts();
    assert_eq!(counts.queries, u64::from(n));
    assert_eq!(
        counts.answered + counts.named_none + counts.skipped,
        counts.queries
    );
}

#[test]
fn mistakes_and_skips_happen_at_their_rates_and_are_counted() {
    let config = PartialTeacherConfig {
        mistake: 0.2,
        skip: 0.3,
        ..rational()
    };
    let user = walker_user(5);
    let mut sut = PartialTeacher::new(user.clone(), config, 9).unwrap();
    let (mut wrong, mut answered, n) = (0u32, 0u32, 5000u32);
    for k in 0..n {
        let t = f64::from(k % 25);
        // Far below the target: the right answer is always "increase".
        if let Some(said) = sut.answer(t, &[user.at(t)[0] - 1.0]) {
            answered += 1;
            wrong += u32::from(said[0].1 == Preference::Direction(Direction::Decrease));
        }
    }
    let counts = sut.counts();
    let skip_rate = counts.skipped as f64 / f64::from(n);
    let mistake_rate = f64::from(wrong) / f64::from(answered);
    assert!((skip_rate - 0.3).abs() < 0.03, "skips {skip_rate}");
    assert!((mistake_rate - 0.2).abs() < 0.03, "mistakes {mistake_rate}");
    assert_eq!(counts.mistakes, u64::from(wrong));
    assert_eq!(counts.answered, u64::from(answered));
}

#[test]
fn the_same_seed_gives_the_same_answers() {
    let run = |seed| {
        let mut sut =
            PartialTeacher::new(swarm_user(1), PartialTeacherConfig::default(), seed).unwrap();
        (0..600)
            .filter_map(|k| sut.observe(f64::from(k) * 0.05, &[1.0, 0.7, 1.0, 4.0]))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(2), run(2));
    assert_ne!(run(2), run(3));
}

#[test]
fn the_pdp_error_is_zero_on_the_target_and_counts_in_units_of_each_range() {
    let user = walker_user(1);
    let times = [0.0, 10.0, 20.0];
    let on: Vec<Vec<f64>> = times.iter().map(|&t| user.at(t)).collect();
    assert_eq!(user.error(&times, &on), 0.0);
    let off: Vec<Vec<f64>> = on.iter().map(|r| vec![r[0] + 0.8]).collect();
    assert!(
        (user.error(&times, &off) - 0.1).abs() < 1e-12,
        "0.8 of a range of 8"
    );
}

#[test]
fn bad_teacher_settings_are_refused_by_name() {
    let bad = PartialTeacherConfig {
        skip: 1.5,
        ..PartialTeacherConfig::default()
    };
    let error = PartialTeacher::new(walker_user(0), bad, 0).unwrap_err();
    assert!(error.to_string().contains("skip = 1.5"), "{error}");
}
