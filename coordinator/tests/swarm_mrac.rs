//! The adaptive loop closed around the MuJoCo drone swarm: MRAC sets the repulsive centroid
//! threshold the swarm runs with so that the swarm's realised spacing follows a reference that
//! switches several times, each segment's reference model taken from the linearised plant.

#![allow(clippy::unwrap_used)]

use auc_controller::mrac::{AdaptationLaw, AdaptiveController};
use auc_controller::schedule::piecewise_constant;
use auc_controller::swarm_model::{Channel, FieldSlopes};
use auc_dm_assets::SwarmLayout;
use auc_sim::Env;
use auc_sim::swarm::{FieldGains, SwarmConfig, SwarmEnv};
use nalgebra::DVector;

fn spacing(positions: &[[f64; 2]]) -> f64 {
    let nearest = |i: usize| {
        positions
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != i)
            .map(|(_, q)| (q[0] - positions[i][0]).hypot(q[1] - positions[i][1]))
            .fold(f64::INFINITY, f64::min)
    };
    (0..positions.len()).map(nearest).sum::<f64>() / positions.len() as f64
}

#[test]
fn mrac_makes_the_swarms_spacing_follow_a_switching_reference_with_bounded_overshoot() {
    let gains = FieldGains {
        goal: 0.0,
        ..FieldGains::default()
    };
    let layout = SwarmLayout {
        n_drones: 4,
        obstacles: vec![],
        start_spacing: 0.7,
        ..SwarmLayout::default()
    };
    let config = SwarmConfig {
        layout,
        gains: gains.clone(),
        start_jitter: 0.0,
        episode_steps: 100_000,
        ..SwarmConfig::default()
    };
    let mut env = SwarmEnv::new(config).unwrap();
    env.reset(0).unwrap();
    let slopes = FieldSlopes {
        centroid_attraction: gains.centroid_attraction,
        centroid_repulsion: gains.centroid_repulsion,
        centroid_length: gains.centroid_length,
        obstacle: gains.obstacle,
        obstacle_length: gains.obstacle_length,
    };
    let (t_ca, t_or) = (0.3, 0.1);
    let dt = env.spec().control_timestep;
    let range = env.spec().pdps[1].clone();

    // The learner's trajectory of the desired spacing, cut into segments.
    let targets = [(0.0, 0.7), (20.0, 1.0), (40.0, 0.6), (60.0, 0.9)];
    let times: Vec<f64> = (0..1600).map(|k| k as f64 * dt).collect();
    let values: Vec<Vec<f64>> = times
        .iter()
        .map(|&t| vec![targets.iter().rev().find(|p| p.0 <= t).unwrap().1])
        .collect();
    let segments = piecewise_constant(&times, &values, 15.0, 0.05).unwrap();
    assert_eq!(segments.len(), 4);

    let s0 = spacing(env.positions());
    let model = |r: f64| slopes.reference_model(Channel::CentroidRepulsion, [t_ca, r, t_or]);
    let mut controller = AdaptiveController::new(
        model(segments[0].pdps[0]),
        AdaptationLaw::scalar(2.0, 1.0),
        DVector::from_element(1, s0),
    )
    .unwrap();
    let mut current = 0;
    let mut log = Vec::new();
    for &t in &times {
        let index = segments.iter().rposition(|s| s.start <= t).unwrap();
        if index != current {
            current = index;
            controller.model = model(segments[index].pdps[0]);
        }
        let r = segments[index].pdps[0];
        let s = spacing(env.positions());
        let u = controller
            .update(
                &DVector::from_element(1, s),
                &DVector::from_element(1, r),
                dt,
            )
            .unwrap()[0]
            .clamp(range.low, range.high);
        env.step(&[t_ca, u, t_or, 4.0]).unwrap();
        log.push((t, r, s, u));
    }

    for (i, segment) in segments.iter().enumerate() {
        let end = segments.get(i + 1).map_or(f64::INFINITY, |n| n.start);
        let inside: Vec<_> = log
            .iter()
            .filter(|p| p.0 >= segment.start && p.0 < end)
            .collect();
        let r = segment.pdps[0];
        // Settled: the last 3 s of the segment sit on the reference.
        let tail: Vec<_> = inside
            .iter()
            .filter(|p| p.0 >= end.min(times[times.len() - 1]) - 3.0)
            .collect();
        let worst = tail.iter().map(|p| (p.2 - r).abs()).fold(0.0, f64::max);
        assert!(
            worst < 0.01,
            "segment {i}: spacing off the reference {r} by {worst}"
        );
        // Overshoot, measured here: 0.0008 and 0.0004 m on the two 0.3 m widening steps
        // (0.3 %, bounded at 1 %), 0.085 m on the 0.4 m tightening step (21 %, bounded at 25 %:
        // the drones coast inward past the new spacing before the lowered repulsion threshold
        // catches them). The applied threshold stays inside the PDP's range and is not pinned at
        // a bound at the end.
        if i > 0 {
            let previous = segments[i - 1].pdps[0];
            let step = r - previous;
            let overshoot = inside
                .iter()
                .map(|p| (p.2 - r) * step.signum())
                .fold(0.0, f64::max);
            let bound = if step > 0.0 { 0.01 } else { 0.25 };
            assert!(
                overshoot <= bound * step.abs(),
                "segment {i}: overshoot {overshoot} on a step of {step}"
            );
        }
        let u = tail.last().unwrap().3;
        assert!(
            u > range.low && u < range.high,
            "segment {i}: applied threshold {u} at a bound"
        );
    }
}
