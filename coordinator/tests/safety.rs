//! The safety model as the learner sees it: `p_safe` at recorded swarm states becomes the
//! learner's safety term, and the term pulls the predicted trajectory towards it where the user
//! said nothing.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use auc_controller::sac::{Sac, SacConfig};
use auc_controller::safety::SafetyModel;
use auc_coordinator::commands::learn::pdp_space;
use auc_learner::{Gplvm, GplvmConfig, SafetyTerm, Sample};
use auc_sim::Env;
use auc_sim::swarm::{SwarmConfig, SwarmEnv};

#[test]
fn p_safe_at_recorded_states_pulls_the_learners_trajectory_towards_it() {
    let mut env = SwarmEnv::new(SwarmConfig::default()).unwrap();
    let spec = env.spec().clone();
    let config = SacConfig {
        hidden: vec![16, 16],
        seed: 3,
        ..SacConfig::default()
    };
    // The safety model's input: the swarm's observation and two clearances per drone.
    let n = env.config().layout.n_drones;
    let agent = Sac::new(spec.observation_dim + 2 * n, spec.pdps.len(), config).unwrap();
    let model = SafetyModel::new(agent.policy().unwrap(), &env.config().layout).unwrap();
    let mut other = env.config().clone();
    other.layout.n_drones = 5;
    let refused = SafetyModel::new(agent.policy().unwrap(), &other.layout)
        .unwrap_err()
        .to_string();
    assert!(refused.contains("a swarm of 5 drones"), "{refused}");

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
    let term = SafetyTerm {
        lambda: 5.0,
        epsilon: 0.02,
        anchors: model.anchors(&states).unwrap(),
    };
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

    // The user spoke about the attractive threshold only, through the episode.
    let samples: Vec<Sample> = (0..10)
        .map(|i| Sample::new(2.0 * i as f64 + 0.3, BTreeMap::from([(0, 3.5)])))
        .collect();
    let space = pdp_space(&spec);
    let config = GplvmConfig {
        latent_dims: 2,
        initial_iterations: 400,
        ..GplvmConfig::default()
    };
    let times: Vec<f64> = term.anchors.iter().map(|a| a.0).collect();
    let fit = |with: Option<&auc_learner::SafetyTerm>| {
        let mut gplvm = Gplvm::new(&space, &samples, config.clone()).unwrap();
        gplvm.set_safety(with.cloned()).unwrap();
        gplvm.fit(config.initial_iterations).unwrap();
        gplvm.predict(&times).unwrap().mean
    };
    // Distance to p_safe of the PDPs the user left out, in fractions of their ranges.
    let gap = |mean: &[Vec<f64>]| {
        mean.iter()
            .zip(&term.anchors)
            .map(|(m, (_, safe))| {
                (1..4)
                    .map(|d| {
                        (m[d] - safe[d].unwrap()).abs() / (spec.pdps[d].high - spec.pdps[d].low)
                    })
                    .sum::<f64>()
            })
            .sum::<f64>()
    };
    let (free, safe) = (fit(None), fit(Some(&term)));
    assert!(
        gap(&safe) < 0.25 * gap(&free),
        "gap to p_safe {} with the term, {} without",
        gap(&safe),
        gap(&free)
    );
    // What the user did say stands.
    for m in &safe {
        assert!(
            (m[0] - 3.5).abs() < 0.05,
            "the attractive threshold moved to {}",
            m[0]
        );
    }
}
