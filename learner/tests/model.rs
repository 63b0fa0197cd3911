//! The model's behaviour: fitting, warm starts, predictions away from feedback, queries and the
//! safety term.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use auc_learner::query::select_queries;
use auc_learner::{Ensemble, Gplvm, GplvmConfig, PdpSpace, SafetyTerm, Sample};

const DURATION: f64 = 20.0;

fn truth(t: f64) -> [f64; 3] {
    let h = (2.0 * std::f64::consts::PI * t / DURATION).sin();
    [h, 0.5 * h + 0.2, -h]
}

/// Samples in the first half of the episode only, each naming two of the three PDPs.
fn first_half(n: usize) -> Vec<Sample> {
    (0..n)
        .map(|i| {
            let t = 0.5 * DURATION * i as f64 / n as f64;
            let p = truth(t);
            let skip = i % 3;
            let targets: BTreeMap<usize, f64> =
                (0..3).filter(|&d| d != skip).map(|d| (d, p[d])).collect();
            Sample::new(t, targets)
        })
        .collect()
}

fn config() -> GplvmConfig {
    GplvmConfig {
        latent_dims: 1,
        initial_iterations: 400,
        update_iterations: 60,
        ..GplvmConfig::default()
    }
}

fn fitted(samples: &[Sample]) -> Gplvm {
    let mut sut = Gplvm::new(&PdpSpace::unbounded(3, DURATION), samples, config()).unwrap();
    sut.fit(sut.config().initial_iterations).unwrap();
    sut
}

#[test]
fn training_raises_the_elbo() {
    let samples = first_half(12);
    let mut sut = Gplvm::new(&PdpSpace::unbounded(3, DURATION), &samples, config()).unwrap();
    let batch: Vec<usize> = (0..samples.len()).collect();
    let eps = vec![0.0; samples.len()];
    let before = sut.elbo_terms(&batch, &eps).unwrap().elbo;
    sut.fit(300).unwrap();
    let after = sut.elbo_terms(&batch, &eps).unwrap().elbo;
    assert!(after > before, "ELBO {before} -> {after}");
}

#[test]
fn predictions_follow_the_feedback_and_widen_away_from_it() {
    let sut = fitted(&first_half(12));
    let times = [2.5, 17.5];
    let p = sut.predict(&times).unwrap();
    for d in 0..3 {
        assert!(
            (p.mean[0][d] - truth(2.5)[d]).abs() < 0.15,
            "PDP {d} at 2.5 s: {}",
            p.mean[0][d]
        );
        assert!(
            p.var[1][d] > 4.0 * p.var[0][d],
            "PDP {d}: var {} near feedback, {} far",
            p.var[0][d],
            p.var[1][d]
        );
    }
}

#[test]
fn queries_go_where_the_model_is_least_sure_and_keep_their_spacing() {
    let sut = fitted(&first_half(12));
    let grid: Vec<f64> = (0..=40).map(|i| DURATION * i as f64 / 40.0).collect();
    let picked = select_queries(&sut, &grid, 3, 2.0).unwrap();
    assert_eq!(picked.len(), 3);
    assert!(picked.iter().all(|&t| t > 0.5 * DURATION), "{picked:?}");
    for (i, a) in picked.iter().enumerate() {
        for b in &picked[i + 1..] {
            assert!((a - b).abs() >= 2.0, "{picked:?}");
        }
    }
}

#[test]
fn a_warm_start_keeps_what_was_learned_and_takes_in_the_new_item() {
    let mut samples = first_half(12);
    let mut sut = fitted(&samples);
    let far = 16.0;
    let before = sut.predict(&[2.5, far]).unwrap();
    let new = Sample::new(far, [(0, truth(far)[0])].into_iter().collect());
    sut.add_samples(std::slice::from_ref(&new)).unwrap();
    assert_eq!(sut.len(), 13);
    sut.fit(sut.config().update_iterations).unwrap();
    let after = sut.predict(&[2.5, far]).unwrap();
    // Where feedback already was, the prediction stays put.
    assert!((after.mean[0][1] - before.mean[0][1]).abs() < 0.1);
    // Where the new item is, the named PDP moved to it and the others followed.
    let gap = |p: &auc_learner::Prediction, d: usize| (p.mean[1][d] - truth(far)[d]).abs();
    assert!(gap(&after, 0) < gap(&before, 0));
    assert!(after.var[1][0] < before.var[1][0]);
    for d in 1..3 {
        assert!(
            gap(&after, d) < gap(&before, d),
            "PDP {d}, not named, at {far} s: {} → {} against the truth {}",
            before.mean[1][d],
            after.mean[1][d],
            truth(far)[d]
        );
    }
    samples.push(new);
    // The warm start went on from the first fit: its iterations add up.
    assert_eq!(
        sut.iterations(),
        sut.config().initial_iterations + sut.config().update_iterations
    );
}

#[test]
fn the_safety_term_pulls_the_trajectory_towards_safe_values() {
    let samples = first_half(12);
    let safe_value = 0.9;
    let anchors: Vec<(f64, Vec<Option<f64>>)> = (0..8)
        .map(|i| (11.0 + i as f64, vec![Some(safe_value), None, None]))
        .collect();
    let far: Vec<f64> = (0..8).map(|i| 11.0 + i as f64).collect();
    let free = fitted(&samples).predict(&far).unwrap();
    let mut sut = Gplvm::new(&PdpSpace::unbounded(3, DURATION), &samples, config()).unwrap();
    sut.set_safety(Some(SafetyTerm {
        lambda: 5.0,
        epsilon: 0.05,
        anchors,
    }))
    .unwrap();
    sut.fit(sut.config().initial_iterations).unwrap();
    let safe = sut.predict(&far).unwrap();
    let gap = |p: &auc_learner::Prediction| {
        p.mean
            .iter()
            .map(|m| (m[0] - safe_value).abs())
            .sum::<f64>()
    };
    assert!(
        gap(&safe) < 0.5 * gap(&free),
        "with safety {} vs without {}",
        gap(&safe),
        gap(&free)
    );
}

#[test]
fn deviations_within_the_safety_threshold_cost_nothing() {
    let samples = first_half(12);
    let anchors = vec![(15.0, vec![Some(0.0), Some(0.0), Some(0.0)])];
    let free = fitted(&samples).params().unwrap();
    let mut sut = Gplvm::new(&PdpSpace::unbounded(3, DURATION), &samples, config()).unwrap();
    sut.set_safety(Some(SafetyTerm {
        lambda: 5.0,
        epsilon: 1e6,
        anchors,
    }))
    .unwrap();
    sut.fit(sut.config().initial_iterations).unwrap();
    assert!(
        sut.params().unwrap() == free,
        "a flat penalty has no gradient, so training is unchanged"
    );
}

#[test]
fn bad_settings_and_inputs_are_refused() {
    let space = PdpSpace::unbounded(3, DURATION);
    let samples = first_half(4);
    assert!(Gplvm::new(&space, &[], config()).is_err());
    assert!(
        Gplvm::new(
            &space,
            &samples,
            GplvmConfig {
                latent_dims: 3,
                ..config()
            }
        )
        .is_err()
    );
    let outside = Sample::new(99.0, [(0, 1.0)].into_iter().collect());
    assert!(Gplvm::new(&space, std::slice::from_ref(&outside), config()).is_err());
    let mut sut = Gplvm::new(&space, &samples, config()).unwrap();
    assert!(sut.add_samples(&[outside]).is_err());
    assert_eq!(sut.len(), 4);
    assert!(sut.predict(&[f64::NAN]).is_err());
    let bad_anchor = SafetyTerm {
        lambda: 1.0,
        epsilon: 0.1,
        anchors: vec![(5.0, vec![Some(1.0)])],
    };
    assert!(sut.set_safety(Some(bad_anchor)).is_err());
}

#[test]
fn an_ensemble_keeps_the_best_start_first_and_only_starts_near_its_elbo() {
    let space = PdpSpace::unbounded(3, DURATION);
    let samples = first_half(12);
    let config = GplvmConfig {
        restarts: vec![0.05, 0.3],
        ..config()
    };
    let all = Ensemble::fit_new(&space, &samples, &config, None).unwrap();
    let scores = all.scores().to_vec();
    assert!(!scores.is_empty() && scores.len() <= 3);
    assert!(scores.windows(2).all(|w| w[0] >= w[1]), "{scores:?}");
    assert!(
        scores
            .iter()
            .all(|s| *s >= scores[0] - config.ensemble_within)
    );
    // With no margin only the best start is kept: the same model as the best of the others.
    let best = Ensemble::fit_new(
        &space,
        &samples,
        &GplvmConfig {
            ensemble_within: 0.0,
            ..config.clone()
        },
        None,
    )
    .unwrap();
    assert_eq!(best.members().len(), 1);
    assert_eq!(best.params().unwrap()[0], all.params().unwrap()[0]);
    // One start is the plain model.
    let one = Ensemble::fit_new(
        &space,
        &samples,
        &GplvmConfig {
            restarts: Vec::new(),
            ..config
        },
        None,
    )
    .unwrap();
    assert_eq!(
        one.params().unwrap(),
        vec![fitted(&samples).params().unwrap()]
    );
}

#[test]
fn an_ensemble_predicts_the_mixture_of_its_members_and_updates_them_all() {
    let space = PdpSpace::unbounded(3, DURATION);
    let samples = first_half(12);
    let members: Vec<Gplvm> = [0.1, 0.3]
        .iter()
        .map(|&time_lengthscale| {
            let mut m = Gplvm::new(
                &space,
                &samples,
                GplvmConfig {
                    time_lengthscale,
                    ..config()
                },
            )
            .unwrap();
            m.fit(100).unwrap();
            m
        })
        .collect();
    let times = [1.0, 5.0, 15.0];
    let each: Vec<_> = members.iter().map(|m| m.predict(&times).unwrap()).collect();
    let mut sut = Ensemble::from_members(members).unwrap();
    let mixed = sut.predict(&times).unwrap();
    for (r, row) in mixed.mean.iter().enumerate() {
        for (d, m) in row.iter().enumerate() {
            let expected = 0.5 * (each[0].mean[r][d] + each[1].mean[r][d]);
            assert!((m - expected).abs() < 1e-12);
            // The variance holds the members' disagreement.
            let spread = 0.25 * (each[0].mean[r][d] - each[1].mean[r][d]).powi(2);
            let within = 0.5 * (each[0].var[r][d] + each[1].var[r][d]);
            assert!((mixed.var[r][d] - within - spread).abs() < 1e-9);
        }
    }
    let before = sut.params().unwrap();
    sut.add_samples(&first_half(2)[1..]).unwrap();
    sut.fit(5).unwrap();
    let after = sut.params().unwrap();
    assert!(sut.members().iter().all(|m| m.len() == 13));
    assert!(before.iter().zip(&after).all(|(b, a)| b != a));
    // A sample outside the space reaches no member.
    let outside = Sample::new(2.0 * DURATION, [(0, 1.0)].into_iter().collect());
    assert!(sut.add_samples(&[outside]).is_err());
    assert!(sut.members().iter().all(|m| m.len() == 13));
    assert!(Ensemble::from_members(Vec::new()).is_err());
}
