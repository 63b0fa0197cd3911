//! How the DeepMind Control environments refuse bad input and report divergence.

// Helpers here are test code too: a panic is the failure report.
#![allow(clippy::unwrap_used)]

use auc_dm_assets::Layout;
use auc_sim::Domain;
use auc_sim::dmc::DmcEnv;
use auc_sim::{Env, SimError};

fn walker() -> DmcEnv {
    DmcEnv::new(Domain::WALKER_WALK, &Layout::from_env()).unwrap()
}

#[test]
fn a_state_with_a_runaway_velocity_is_reported_as_physics_diverged_by_warning_name() {
    let mut sut = walker();
    sut.reset(0).unwrap();
    let mut state = sut.integration_state();
    let nq = sut.spec().model_sizes.nq;
    // mjSTATE_INTEGRATION starts with time, then qpos, then qvel.
    state[1 + nq] = 1e11;
    sut.restore(&state).unwrap();
    match sut.step(&[0.0; 6]) {
        Err(SimError::PhysicsDiverged { warnings, .. }) => {
            assert!(warnings.contains("mjWARN_BADQVEL"), "{warnings}");
        }
        other => panic!("expected divergence, got {other:?}"),
    }
    assert!(matches!(sut.step(&[0.0; 6]), Err(SimError::NotRunning(_))));
}

#[test]
fn bad_actions_are_refused_and_change_nothing() {
    let mut sut = walker();
    sut.reset(0).unwrap();
    let before = sut.integration_state();
    assert!(matches!(
        sut.step(&[0.0; 5]),
        Err(SimError::LengthMismatch {
            expected: 6,
            got: 5,
            ..
        })
    ));
    assert!(matches!(
        sut.step(&[0.0, 0.0, f64::INFINITY, 0.0, 0.0, 0.0]),
        Err(SimError::NotFinite { index: 2, .. })
    ));
    assert_eq!(sut.integration_state(), before);
    sut.step(&[0.0; 6]).unwrap();
}

#[test]
fn a_state_of_the_wrong_length_or_with_nan_is_refused() {
    let mut sut = walker();
    let n = sut.spec().integration_state_len;
    assert!(matches!(
        sut.restore(&vec![0.0; n - 1]),
        Err(SimError::LengthMismatch { got, .. }) if got == n - 1
    ));
    let mut state = vec![0.0; n];
    state[3] = f64::NAN;
    assert!(matches!(
        sut.restore(&state),
        Err(SimError::NotFinite { index: 3, .. })
    ));
}

#[test]
fn a_seed_numpy_cannot_take_is_refused() {
    let mut sut = walker();
    assert!(matches!(
        sut.reset(1 << 32),
        Err(SimError::SeedOutOfRange { .. })
    ));
}

#[test]
fn stepping_before_reset_is_refused() {
    let mut sut = walker();
    assert!(matches!(sut.step(&[0.0; 6]), Err(SimError::NotRunning(_))));
}

#[test]
fn without_setup_the_error_names_the_missing_model_and_the_remedy() {
    let message = DmcEnv::new(Domain::CHEETAH_RUN, &Layout::under("/nonexistent/.deps"))
        .unwrap_err()
        .to_string();
    assert!(message.contains("suite/walker.xml"), "{message}");
    assert!(message.contains("cargo xtask setup"), "{message}");
}
