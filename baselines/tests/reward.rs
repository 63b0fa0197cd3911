//! The reward ensemble learns a known reward from an oracle teacher's labels.

#![allow(clippy::unwrap_used)]

use auc_baselines::{RewardConfig, RewardModel, Segment, Selection, Teacher, TeacherConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DIM: usize = 4;
const H: usize = 10;

/// The toy task's true reward of one (observation, action) row.
fn true_reward(x: &[f32]) -> f64 {
    let x: Vec<f64> = x.iter().map(|&v| f64::from(v)).collect();
    (1.5 * x[0] - x[1] + 0.5 * x[2] * x[3]).tanh()
}

/// A random segment: features `[H, DIM]` and the teacher's view of it.
fn segment(rng: &mut ChaCha8Rng) -> (Vec<f32>, Segment) {
    // A random walk, so segments differ in where they go, not only in noise.
    let mut x = vec![0.0f32; H * DIM];
    let start: Vec<f32> = (0..DIM).map(|_| rng.random_range(-1.0..1.0)).collect();
    for t in 0..H {
        for d in 0..DIM {
            let previous = if t == 0 {
                start[d]
            } else {
                x[(t - 1) * DIM + d]
            };
            x[t * DIM + d] = previous + rng.random_range(-0.2..0.2);
        }
    }
    let rewards: Vec<f64> = x.chunks(DIM).map(true_reward).collect();
    (x, Segment::new(rewards, vec![0.0; H]).unwrap())
}

fn small() -> RewardConfig {
    RewardConfig {
        hidden: 64,
        max_epochs: 200,
        learning_rate: 1e-3,
        ..RewardConfig::default()
    }
}

#[test]
fn the_ensemble_ranks_held_out_pairs_as_the_true_reward_does() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut teacher = Teacher::new(TeacherConfig::oracle().unbiased(), 2).unwrap();
    let mut model = RewardModel::new(DIM, small(), 3).unwrap();
    let train: Vec<_> = (0..400)
        .map(|_| (segment(&mut rng), segment(&mut rng)))
        .collect();
    let round = teacher
        .label(
            &train
                .iter()
                .map(|((_, a), (_, b))| (a.clone(), b.clone()))
                .collect::<Vec<_>>(),
        )
        .unwrap();
    let labelled: Vec<_> = round
        .labels
        .iter()
        .map(|&(k, label)| (train[k].0.0.clone(), train[k].1.0.clone(), label))
        .collect();
    model.add(&labelled).unwrap();
    let report = model.learn().unwrap();
    assert!(report.accuracy > 0.9, "{report:?}");

    let held_out: Vec<_> = (0..500)
        .map(|_| (segment(&mut rng), segment(&mut rng)))
        .collect();
    let agree = held_out
        .iter()
        .filter(|((xa, sa), (xb, sb))| {
            let learned_a: f32 = model.reward(xa).unwrap().iter().sum();
            let learned_b: f32 = model.reward(xb).unwrap().iter().sum();
            let true_a: f64 = sa.rewards().iter().sum();
            let true_b: f64 = sb.rewards().iter().sum();
            (learned_a > learned_b) == (true_a > true_b)
        })
        .count();
    let fraction = agree as f64 / held_out.len() as f64;
    assert!(fraction >= 0.9, "agreement {fraction}, training {report:?}");
}

#[test]
fn informed_selection_picks_the_pairs_the_members_disagree_on() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut model = RewardModel::new(DIM, small(), 6).unwrap();
    let candidates: Vec<_> = (0..50)
        .map(|_| (segment(&mut rng).0, segment(&mut rng).0))
        .collect();
    let p = model.preference_probabilities(&candidates).unwrap();
    let std = |k: usize| {
        let v: Vec<f64> = p.iter().map(|m| m[k]).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
    };
    let picked = model
        .select(Selection::Disagreement, &candidates, 5)
        .unwrap();
    assert_eq!(picked.len(), 5);
    let threshold = std(picked[4]);
    for k in (0..50).filter(|k| !picked.contains(k)) {
        assert!(std(k) <= threshold);
    }
    // Entropy: the members' mean entropy of their preference, highest first.
    let entropy_of = |k: usize| {
        p.iter()
            .map(|m| {
                let (a, b) = (m[k].clamp(1e-12, 1.0), (1.0 - m[k]).clamp(1e-12, 1.0));
                -(a * a.ln() + b * b.ln())
            })
            .sum::<f64>()
            / p.len() as f64
    };
    let entropy = model.select(Selection::Entropy, &candidates, 5).unwrap();
    assert_eq!(entropy.len(), 5);
    assert!(
        entropy
            .windows(2)
            .all(|w| entropy_of(w[0]) >= entropy_of(w[1]))
    );
    for k in (0..50).filter(|k| !entropy.contains(k)) {
        assert!(entropy_of(k) <= entropy_of(entropy[4]));
    }
    assert!(entropy_of(entropy[0]) > entropy_of(entropy[4]) || entropy != picked);
    // Uniform: five different pairs each time, and over many draws every pair comes up.
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..100 {
        let uniform = model.select(Selection::Uniform, &candidates, 5).unwrap();
        let distinct: std::collections::BTreeSet<_> = uniform.iter().copied().collect();
        assert_eq!(distinct.len(), 5, "{uniform:?}");
        seen.extend(distinct);
    }
    assert_eq!(seen.len(), 50, "uniform selection never picked some pairs");
}

#[test]
fn malformed_pairs_are_refused_and_nothing_is_added() {
    let mut model = RewardModel::new(DIM, small(), 0).unwrap();
    let good = vec![0.0f32; H * DIM];
    let mut bad = good.clone();
    bad[3] = f32::NAN;
    let error = model
        .add(&[
            (good.clone(), good.clone(), auc_baselines::Label::First),
            (good.clone(), bad, auc_baselines::Label::First),
        ])
        .unwrap_err();
    assert!(error.to_string().contains("labelled pair 1"), "{error}");
    assert_eq!(model.labelled(), 0);
    assert!(model.learn().is_err());
    assert!(model.reward(&[0.0; 3]).is_err());
}
