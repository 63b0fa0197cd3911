//! The DeepMind Control tasks against golden values recorded from dm_control 1.0.50
//! (`scripts/golden_dmc.py`): resets, every reward of a whole episode, final states and
//! observations, all to the bit.

// Helpers here are test code too: a panic is the failure report.
#![allow(clippy::unwrap_used)]

use auc_dm_assets::{DmcTask, Layout};
use auc_sim::Env;
use auc_sim::dmc::DmcEnv;
use serde::Deserialize;

#[derive(Deserialize)]
struct Reset {
    integration_state: Vec<f64>,
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    observation: Vec<f64>,
}

#[derive(Deserialize)]
struct Golden {
    seed: u64,
    reset: Reset,
    actions: Vec<Vec<f64>>,
    rewards: Vec<f64>,
    rewards_numpy_default: Vec<f64>,
    final_qpos: Vec<f64>,
    final_qvel: Vec<f64>,
    final_observation: Vec<f64>,
}

fn golden(task: DmcTask) -> Golden {
    let path = format!(
        "{}/tests/golden/{}.json",
        env!("CARGO_MANIFEST_DIR"),
        task.name()
    );
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn sut(task: DmcTask) -> DmcEnv {
    DmcEnv::new(task, &Layout::from_env()).unwrap_or_else(|e| panic!("{task}: {e}"))
}

#[track_caller]
fn assert_bits_eq(what: &str, got: &[f64], expected: &[f64]) {
    assert_eq!(got.len(), expected.len(), "{what}: length");
    if let Some(i) = (0..got.len()).find(|&i| got[i].to_bits() != expected[i].to_bits()) {
        panic!(
            "{what}[{i}]: got {:?}, dm_control has {:?}",
            got[i], expected[i]
        );
    }
}

fn reset_from_seed_is_dm_controls_first_reset(task: DmcTask) {
    let golden = golden(task);
    let mut sut = sut(task);
    let observation = sut.reset(golden.seed).unwrap();
    let data = sut.physics().data();
    assert_bits_eq("qpos", data.qpos(), &golden.reset.qpos);
    assert_bits_eq("qvel", data.qvel(), &golden.reset.qvel);
    assert_bits_eq(
        "integration state",
        &sut.integration_state(),
        &golden.reset.integration_state,
    );
    assert_bits_eq("reset observation", &observation, &golden.reset.observation);
    assert_eq!(observation.len(), sut.spec().observation_dim);
}

fn an_episode_from_the_recorded_state_reproduces_every_reward_and_the_final_state(task: DmcTask) {
    let golden = golden(task);
    let mut sut = sut(task);
    assert_eq!(sut.spec().episode_steps, golden.actions.len());
    sut.restore(&golden.reset.integration_state).unwrap();
    let mut rewards = Vec::new();
    let mut last = None;
    for (k, action) in golden.actions.iter().enumerate() {
        let step = sut.step(action).unwrap();
        assert_eq!(step.done, k + 1 == golden.actions.len(), "done at step {k}");
        assert_eq!(step.pdps.len(), 1);
        rewards.push(step.reward);
        last = Some(step);
    }
    assert_bits_eq("rewards", &rewards, &golden.rewards);
    let data = sut.physics().data();
    assert_bits_eq("final qpos", data.qpos(), &golden.final_qpos);
    assert_bits_eq("final qvel", data.qvel(), &golden.final_qvel);
    let last = last.expect("a step");
    assert_bits_eq(
        "final observation",
        &last.observation,
        &golden.final_observation,
    );
    assert!(
        sut.step(&golden.actions[0]).is_err(),
        "a step after the episode ended is refused"
    );
}

/// NumPy's AVX-512 `exp`/`log` may differ from libm's in the last bit; the rewards dm_control
/// computes with NumPy's default dispatch must then be within an ULP of ours.
fn rewards_are_within_an_ulp_of_numpys_default_dispatch(task: DmcTask) {
    let golden = golden(task);
    for (k, (a, b)) in golden
        .rewards
        .iter()
        .zip(&golden.rewards_numpy_default)
        .enumerate()
    {
        let ulps = (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
        assert!(ulps <= 1, "{task} step {k}: {a:?} vs {b:?}");
    }
}

macro_rules! golden_tests {
    ($($module:ident => $task:expr),* $(,)?) => {$(
        mod $module {
            use super::*;

            #[test]
            fn reset_from_seed_is_dm_controls_first_reset_to_the_bit() {
                reset_from_seed_is_dm_controls_first_reset($task);
            }

            #[test]
            fn an_episode_from_the_recorded_state_matches_dm_control_to_the_bit() {
                an_episode_from_the_recorded_state_reproduces_every_reward_and_the_final_state($task);
            }

            #[test]
            fn golden_rewards_are_within_an_ulp_of_numpys_default_dispatch() {
                rewards_are_within_an_ulp_of_numpys_default_dispatch($task);
            }
        }
    )*};
}

golden_tests! {
    walker_walk => DmcTask::WalkerWalk,
    cheetah_run => DmcTask::CheetahRun,
    quadruped_walk => DmcTask::QuadrupedWalk,
}
