//! Command profiles, the tracking reward, the PDP-conditioned task wrapper and the safety reward.

#![allow(clippy::unwrap_used)]

use auc_controller::ControllerError;
use auc_controller::behaviour::{
    CommandProfile, CommandRange, PdpConditioned, SafetyReward, VelocityPlant, tracking_reward,
};
use auc_controller::sac::ControlEnv;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const RANGE: CommandRange = CommandRange {
    low: 0.0,
    high: 2.0,
    mean_hold: 5.0,
    margin: 0.5,
};

#[test]
fn a_random_profile_stays_in_range_and_switches_at_random_times() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let sut = CommandProfile::random(&RANGE, 100.0, &mut rng);
    sut.validate().unwrap();
    assert!(
        sut.0.len() > 5,
        "about one switch per 5 s over 100 s: {}",
        sut.0.len()
    );
    // The holds are exponential with mean 5 s: over a long profile their mean is near 5 and
    // their spread is the mean's (an exponential's standard deviation equals its mean). (Short
    // profiles would not do: the hold that crosses the end is cut off, and it is the longest.)
    let long = CommandProfile::random(&RANGE, 40_000.0, &mut rng);
    let holds: Vec<f64> = long.0.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let n = holds.len() as f64;
    let mean = holds.iter().sum::<f64>() / n;
    let sd = (holds.iter().map(|h| (h - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
    // ~8000 holds: the mean's standard error is ~0.06 s.
    assert!(
        (mean - 5.0).abs() < 0.25,
        "mean hold {mean} s over {n} holds"
    );
    assert!(
        (sd / mean - 1.0).abs() < 0.1,
        "sd {sd} s against mean {mean} s"
    );
    assert_eq!(sut.0[0].0, 0.0);
    assert!(sut.0.iter().all(|&(_, v)| (0.0..=2.0).contains(&v)));
    let (t1, v1) = sut.0[1];
    assert_eq!(sut.at(t1 - 1e-9), sut.0[0].1);
    assert_eq!(sut.at(t1), v1);
}

#[test]
fn bad_profiles_are_refused() {
    assert!(CommandProfile(vec![]).validate().is_err());
    assert!(
        CommandProfile(vec![(0.0, 1.0), (0.0, 2.0)])
            .validate()
            .is_err()
    );
    assert!(CommandProfile(vec![(0.0, f64::NAN)]).validate().is_err());
    let late = CommandProfile(vec![(1.5, 1.0), (3.0, 2.0)]).validate();
    let late = late.unwrap_err().to_string();
    assert!(
        late.contains("starts at t = 0") && late.contains("= 1.5"),
        "{late}"
    );
    assert!(CommandProfile(vec![(0.0, 1.0)]).validate().is_ok());
}

#[test]
fn the_tracking_reward_peaks_at_the_command_and_scales_with_posture() {
    assert_eq!(tracking_reward(1.0, 1.0, 1.0, 0.5), 1.0);
    assert!(tracking_reward(1.0, 1.5, 1.0, 0.5) < tracking_reward(1.0, 1.2, 1.0, 0.5));
    assert_eq!(tracking_reward(0.5, 1.0, 1.0, 0.5), 0.5);
}

/// A plant whose speed is its last action.
struct Echo {
    speed: f64,
    t: usize,
}

impl VelocityPlant for Echo {
    fn observation_dim(&self) -> usize {
        1
    }
    fn action_bounds(&self) -> Vec<(f64, f64)> {
        vec![(-3.0, 3.0)]
    }
    fn control_timestep(&self) -> f64 {
        1.0
    }
    fn reset(&mut self, _seed: u64) -> Result<Vec<f64>, ControllerError> {
        self.t = 0;
        Ok(vec![0.0])
    }
    fn step(&mut self, action: &[f64]) -> Result<(Vec<f64>, bool), ControllerError> {
        self.speed = action[0];
        self.t += 1;
        Ok((vec![self.speed], self.t >= 10))
    }
    fn posture(&self) -> f64 {
        1.0
    }
    fn forward_speed(&self) -> f64 {
        self.speed
    }
}

#[test]
fn the_wrapper_appends_the_command_scales_actions_and_rewards_tracking() {
    let profile = CommandProfile(vec![(0.0, 1.5), (5.0, 0.0)]);
    let mut sut = PdpConditioned::new(Echo { speed: 0.0, t: 0 }, RANGE, 10.0).with_profile(profile);
    assert_eq!((sut.observation_dim(), sut.action_dim()), (2, 1));
    let obs = sut.reset(0).unwrap();
    assert_eq!(
        obs,
        vec![0.0, 1.5],
        "the command is the last observation entry"
    );
    // Action 0.5 in [-1, 1] is 1.5 on the plant's [-3, 3]: exactly the command.
    let step = sut.step(&[0.5]).unwrap();
    assert_eq!(step.reward, 1.0);
    for _ in 0..4 {
        sut.step(&[0.5]).unwrap();
    }
    let after_switch = sut.step(&[0.5]).unwrap();
    assert_eq!(
        after_switch.observation[1], 0.0,
        "the command switched at t = 5 s"
    );
    assert!(
        after_switch.reward < 0.02,
        "exp(−4.5): {}",
        after_switch.reward
    );
    let summary = sut.episode_summary().unwrap();
    assert!(
        (summary - 1.5 / 6.0).abs() < 1e-12,
        "mean |error| so far: {summary}"
    );
}

#[test]
fn the_safety_reward_charges_shortfalls_and_collisions() {
    let sut = SafetyReward::default();
    let safe = sut.reward(0.1, 1.0, 1.0, 0);
    assert_eq!(safe, 0.1);
    // 10 per metre below 0.1 m between drones and below 0.3 m to an obstacle, 1 per collision.
    let close = |got: f64, expected: f64| (got - expected).abs() < 1e-12;
    assert!(close(sut.reward(0.1, 0.05, 1.0, 0), 0.1 - 10.0 * 0.05));
    assert!(close(sut.reward(0.1, 1.0, 0.2, 0), 0.1 - 10.0 * 0.1));
    assert!(close(
        sut.reward(0.1, 0.0, 0.0, 0),
        0.1 - 10.0 * (0.1 + 0.3)
    ));
    assert!(close(
        sut.reward(0.1, -0.01, 1.0, 2),
        0.1 - 10.0 * 0.11 - 2.0
    ));
    // At the minima nothing is charged.
    assert_eq!(sut.reward(0.1, 0.1, 0.3, 0), safe);
    assert!(close(sut.reward(-0.2, 1.0, 1.0, 0), -0.2));
}
