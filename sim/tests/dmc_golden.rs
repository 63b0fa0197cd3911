//! The DeepMind Control tasks against golden values recorded from dm_control 1.0.50
//! (`scripts/golden_dmc.py`): resets, every reward and every observation of a whole episode,
//! final states, all to the bit.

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
    /// The flattened observation after every control step, one row per step.
    observations: Vec<Vec<f64>>,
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
    // Each task's domain has its name.
    let domain: auc_sim::Domain = task.name().parse().unwrap();
    DmcEnv::new(domain, &Layout::from_env()).unwrap_or_else(|e| panic!("{task}: {e}"))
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

/// What our environment did over the recorded episode.
struct Replay {
    /// The environment after the last step.
    sut: DmcEnv,
    /// The reward of every step.
    rewards: Vec<f64>,
    /// The observation after every step.
    observations: Vec<Vec<f64>>,
}

/// Restores the recorded integration state and steps the recorded actions: the whole episode,
/// which must end exactly at the last action.
fn replay_recorded_episode(task: DmcTask, golden: &Golden) -> Replay {
    let mut sut = sut(task);
    let steps = golden.actions.len();
    assert_eq!(sut.spec().episode_steps, steps, "{task}: episode length");
    sut.restore(&golden.reset.integration_state).unwrap();
    let mut rewards = Vec::with_capacity(steps);
    let mut observations = Vec::with_capacity(steps);
    for (k, action) in golden.actions.iter().enumerate() {
        let step = sut
            .step(action)
            .unwrap_or_else(|e| panic!("{task} step {k}: {e}"));
        assert_eq!(step.done, k + 1 == steps, "{task}: done at step {k}");
        assert_eq!(step.pdps.len(), 1, "{task}: PDPs at step {k}");
        rewards.push(step.reward);
        observations.push(step.observation);
    }
    Replay {
        sut,
        rewards,
        observations,
    }
}

/// How many representable doubles lie between `a` and `b` (0 when equal, +0 and -0 included).
fn ulps_apart(a: f64, b: f64) -> u64 {
    assert!(!a.is_nan() && !b.is_nan(), "NaN: {a:?} vs {b:?}");
    // Maps the doubles onto the integers in order: negatives below zero, by magnitude.
    fn ordered(x: f64) -> i128 {
        let bits = i128::from(x.to_bits() & !(1 << 63));
        if x.is_sign_negative() { -bits } else { bits }
    }
    u64::try_from((ordered(a) - ordered(b)).unsigned_abs()).unwrap()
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

fn an_episode_from_the_recorded_state_reproduces_every_reward_observation_and_the_final_state(
    task: DmcTask,
) {
    let golden = golden(task);
    let Replay {
        mut sut,
        rewards,
        observations,
    } = replay_recorded_episode(task, &golden);
    assert_bits_eq(&format!("{task} rewards"), &rewards, &golden.rewards);
    assert_eq!(
        observations.len(),
        golden.observations.len(),
        "{task}: number of observations (one per step)"
    );
    for (k, (ours, recorded)) in observations.iter().zip(&golden.observations).enumerate() {
        assert_bits_eq(
            &format!("{task} observation after step {k} (from 0)"),
            ours,
            recorded,
        );
    }
    let data = sut.physics().data();
    assert_bits_eq(
        &format!("{task} final qpos"),
        data.qpos(),
        &golden.final_qpos,
    );
    assert_bits_eq(
        &format!("{task} final qvel"),
        data.qvel(),
        &golden.final_qvel,
    );
    assert_bits_eq(
        &format!("{task} final observation"),
        observations.last().expect("a step"),
        &golden.final_observation,
    );
    assert!(
        sut.step(&golden.actions[0]).is_err(),
        "{task}: a step after the episode ended is refused"
    );
}

/// NumPy's AVX-512 `exp`/`log` may differ from libm's in the last bit; the rewards dm_control
/// computes with NumPy's default dispatch must then be within an ULP of ours.
fn rewards_are_within_an_ulp_of_numpys_default_dispatch(task: DmcTask) {
    let golden = golden(task);
    let ours = replay_recorded_episode(task, &golden).rewards;
    let numpy = &golden.rewards_numpy_default;
    assert_eq!(
        ours.len(),
        numpy.len(),
        "{task}: number of rewards, ours vs NumPy's default dispatch"
    );
    for (k, (&a, &b)) in ours.iter().zip(numpy).enumerate() {
        let ulps = ulps_apart(a, b);
        assert!(
            ulps <= 1,
            "{task} step {k}: ours {a:?}, NumPy's default dispatch {b:?} ({ulps} ULPs apart)"
        );
    }
}

#[test]
fn ulps_apart_counts_representable_doubles() {
    let one_up = f64::from_bits(1.0f64.to_bits() + 1);
    assert_eq!(ulps_apart(1.0, 1.0), 0);
    assert_eq!(ulps_apart(0.0, -0.0), 0);
    assert_eq!(ulps_apart(1.0, one_up), 1);
    assert_eq!(ulps_apart(one_up, 1.0), 1);
    assert_eq!(ulps_apart(-1.0, -one_up), 1);
    let tiny = f64::from_bits(1);
    assert_eq!(ulps_apart(-tiny, tiny), 2);
    assert!(ulps_apart(0.5, 1.0) > 1);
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
                an_episode_from_the_recorded_state_reproduces_every_reward_observation_and_the_final_state($task);
            }

            #[test]
            fn our_rewards_are_within_an_ulp_of_numpys_default_dispatch() {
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
