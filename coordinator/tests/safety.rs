//! The safety model as the learner sees it: `p_safe` at recorded swarm states becomes the
//! learner's safety term, and the term pulls the predicted trajectory towards it where the user
//! said nothing.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use auc_controller::sac::{Sac, SacConfig};
use auc_coordinator::commands::learn::pdp_space;
use auc_coordinator::safety::SafetyModel;
use auc_learner::{Gplvm, GplvmConfig, Sample};
use auc_sim::Env;
use auc_sim::swarm::{SwarmConfig, SwarmEnv};

#[test]
fn p_safe_at_recorded_states_pulls_the_learners_trajectory_towards_it() {
    let mut env = SwarmEnv::new(SwarmConfig::default()).unwrap();
    let spec = env.spec().clone();
    let dir = std::env::temp_dir().join(format!("auc-safety-term-{}", std::process::id()));
    let config = SacConfig {
        hidden: vec![16, 16],
        seed: 3,
        ..SacConfig::default()
    };
    Sac::new(spec.observation_dim, spec.pdps.len(), config)
        .unwrap()
        .save(&dir, serde_json::json!({}))
        .unwrap();
    let mut model = SafetyModel::load(&dir, spec.observation_dim, spec.pdps.clone()).unwrap();
    assert!(
        SafetyModel::load(&dir, spec.observation_dim + 1, spec.pdps.clone())
            .unwrap_err()
            .to_string()
            .contains("takes")
    );

    // States recorded while the swarm flies on its defaults, one every second.
    let defaults: Vec<f64> = spec.pdps.iter().map(|p| p.default).collect();
    let mut observation = env.reset(0).unwrap();
    let mut states = Vec::new();
    for k in 0..400 {
        let t = k as f64 * spec.control_timestep;
        if k % 100 == 50 {
            states.push((t, observation.clone()));
        }
        observation = env.step(&defaults).unwrap().observation;
    }
    let term = model.term(&states, 5.0, 0.02).unwrap();
    assert_eq!(term.anchors.len(), states.len());
    for (t, safe) in &term.anchors {
        assert!(states.iter().any(|s| s.0 == *t));
        for (value, p) in safe.iter().zip(&spec.pdps) {
            let value = value.unwrap();
            assert!(value >= p.low && value <= p.high, "{}: {value}", p.name);
            assert!(!p.integer || value == value.round());
        }
    }
    assert!(model.p_safe(&[f64::NAN; 3]).is_err());

    // The user spoke about the attractive threshold early in the episode only.
    let samples: Vec<Sample> = (0..6)
        .map(|i| Sample {
            t: 0.2 * i as f64,
            targets: BTreeMap::from([(0, 3.5)]),
        })
        .collect();
    let space = pdp_space(&spec);
    let config = GplvmConfig {
        latent_dims: 2,
        initial_iterations: 400,
        ..GplvmConfig::default()
    };
    let times: Vec<f64> = term.anchors.iter().map(|a| a.0).collect();
    let gap = |with: Option<&auc_learner::SafetyTerm>| {
        let mut gplvm = Gplvm::new(&space, &samples, config.clone()).unwrap();
        gplvm.set_safety(with.cloned()).unwrap();
        gplvm.fit(config.initial_iterations).unwrap();
        let prediction = gplvm.predict(&times).unwrap();
        prediction
            .mean
            .iter()
            .zip(&term.anchors)
            .map(|(m, (_, safe))| {
                (1..3)
                    .map(|d| {
                        (m[d] - safe[d].unwrap()).abs() / (spec.pdps[d].high - spec.pdps[d].low)
                    })
                    .sum::<f64>()
            })
            .sum::<f64>()
    };
    let (free, safe) = (gap(None), gap(Some(&term)));
    assert!(
        safe < 0.5 * free,
        "gap to p_safe {safe} with the term, {free} without"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
