//! The DMC tasks' velocity loop around a committed behaviour policy.

#![allow(clippy::unwrap_used)]

use auc_controller::sac::policy::Policy;
use auc_controller::schedule::ReferenceSegment;
use auc_controller::tracking::{Tracking, VelocityMrac, VelocitySettings};
use auc_ipc::message::SimState;

fn walker() -> (Policy, usize, usize) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../policies/walker-walk");
    let (policy, _) = Policy::load(std::path::Path::new(dir)).unwrap();
    let (obs, act) = policy.dims();
    (policy, obs - 1, act)
}

fn state(time: f64, speed: f64, obs_dim: usize) -> SimState {
    SimState::new(1, (0, 0, time), &vec![0.0; obs_dim], (&[speed], &[speed])).unwrap()
}

fn settings(adapt: bool) -> VelocitySettings {
    VelocitySettings {
        rate: 1.0,
        gamma: 0.5,
        command_range: (0.0, 2.0),
        dt: 0.025,
        adapt,
        authority: 0.5,
        filter: 0.0,
        settle: 0.0,
    }
}

#[test]
fn a_walker_slower_than_its_reference_is_commanded_faster_within_the_trained_range() {
    let (policy, obs_dim, act_dim) = walker();
    let bounds = vec![(-1.0, 1.0); act_dim];
    let mut sut = VelocityMrac::new(policy, bounds, settings(true)).unwrap();
    let segment = ReferenceSegment {
        start: 0.0,
        end: 25.0,
        pdps: vec![1.0],
    };
    let mut commands = Vec::new();
    for k in 0..2000 {
        let (action, pdps) = sut
            .act(&state(k as f64 * 0.025, 0.6, obs_dim), &segment)
            .unwrap();
        assert_eq!(action.len(), act_dim);
        assert!(action.iter().all(|a| (-1.0..=1.0).contains(a)));
        commands.push(pdps[0]);
    }
    assert!(commands[100] > 1.0, "{}", commands[100]);
    assert!(commands.windows(2).all(|w| w[1] >= w[0] - 1e-12));
    assert!(commands.iter().all(|c| *c <= 1.5));
    assert_eq!(
        *commands.last().unwrap(),
        1.5,
        "held at the reference plus the loop's authority"
    );
    // A new episode starts the loop afresh; without adaptation the reference is commanded.
    sut.start_episode();
    let (_, pdps) = sut.act(&state(0.0, 0.6, obs_dim), &segment).unwrap();
    assert!(pdps[0] < 1.05, "{}", pdps[0]);
    let (policy, ..) = walker();
    let mut plain = VelocityMrac::new(policy, vec![(-1.0, 1.0); act_dim], settings(false)).unwrap();
    let (_, pdps) = plain.act(&state(0.0, 0.6, obs_dim), &segment).unwrap();
    assert_eq!(pdps, vec![1.0]);
}

#[test]
fn a_policy_of_another_width_is_refused() {
    let (policy, _, act_dim) = walker();
    let err =
        VelocityMrac::new(policy, vec![(-1.0, 1.0); act_dim + 1], settings(true)).unwrap_err();
    assert!(err.to_string().contains("actuators"), "{err}");
}
