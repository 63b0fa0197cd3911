//! The user-biased environment: the phase rides on the observation, the distance is taken in
//! units of each PDP's range at the moment the plant says its PDPs are judged, and nothing is
//! judged before the settling time.

#![allow(clippy::unwrap_used)]

use auc_baselines::PreferenceEnv as _;
use auc_baselines::biased::{EpisodeTime, JudgedPlant, Moment, UserBiased};
use auc_controller::ControllerError;
use auc_controller::sac::{ControlEnv as _, EnvStep};
use auc_ipc::PdpSpec;
use auc_users::{TargetTrajectory, Wish};

/// A plant whose one PDP is what the action says, judged at `moment`.
#[derive(Debug)]
struct Dial(Moment);

impl JudgedPlant for Dial {
    fn observation_dim(&self) -> usize {
        2
    }

    fn action_dim(&self) -> usize {
        1
    }

    fn reset(&mut self, _: u64) -> Result<Vec<f64>, ControllerError> {
        Ok(vec![7.0, 8.0])
    }

    fn step(&mut self, action: &[f64]) -> Result<(EnvStep, Vec<f64>, Moment), ControllerError> {
        let step = EnvStep {
            observation: vec![action[0], 0.0],
            reward: 1.0,
            terminal: false,
            truncated: false,
        };
        Ok((step, vec![action[0]], self.0))
    }
}

const TIME: EpisodeTime = EpisodeTime {
    dt: 0.5,
    duration: 10.0,
    settle: 1.0,
};

fn sut(moment: Moment) -> UserBiased<Dial> {
    let pdp = [PdpSpec::bounded("dial", (0.0, 4.0), 1.0, "")];
    let wish = [Wish {
        band: (1.0, 3.0),
        mood1: 1.0,
        mood2: 0.0,
    }];
    let target = TargetTrajectory::generate(2, &pdp, &wish, TIME.duration).unwrap();
    UserBiased::new(Dial(moment), target, vec![4.0], TIME).unwrap()
}

#[test]
fn the_phase_is_appended_and_the_distance_is_in_units_of_the_range_from_the_settling_time() {
    let mut env = sut(Moment::Start);
    assert_eq!(env.observation_dim(), 3);
    assert_eq!(env.reset(0).unwrap(), [7.0, 8.0, 0.0]);
    // Steps 0 and 1 start at 0 s and 0.5 s: before the settling time, nothing is judged.
    for k in 0..2 {
        let step = env.step(&[0.0]).unwrap();
        assert_eq!(step.observation, [0.0, 0.0, 0.05 * f64::from(k + 1)]);
        assert_eq!(env.pdp_error(), 0.0);
    }
    // Step 2 starts at 1 s: a whole range off is 1, half of it a quarter.
    let target = env.target().at(1.0)[0];
    env.step(&[target + 4.0]).unwrap();
    assert!((env.pdp_error() - 1.0).abs() < 1e-12, "{}", env.pdp_error());
    let target = env.target().at(1.5)[0];
    env.step(&[target - 2.0]).unwrap();
    assert!(
        (env.pdp_error() - 0.25).abs() < 1e-12,
        "{}",
        env.pdp_error()
    );
    // A new episode starts the phase again.
    assert_eq!(env.reset(1).unwrap()[2], 0.0);
}

#[test]
fn a_plant_that_is_judged_at_a_steps_end_is_compared_with_the_target_of_that_moment() {
    let mut env = sut(Moment::End);
    env.reset(0).unwrap();
    // The second step ends at 1 s, the settling time: judged, against the target at 1 s.
    env.step(&[0.0]).unwrap();
    assert_eq!(env.pdp_error(), 0.0, "the first step ends at 0.5 s");
    let at_end = env.target().at(1.0)[0];
    env.step(&[at_end]).unwrap();
    assert_eq!(env.pdp_error(), 0.0);
    // The third runs from 1 s to 1.5 s: the target of its start is not what is asked.
    let at_start = env.target().at(1.0)[0];
    env.step(&[at_start]).unwrap();
    let expected = ((env.target().at(1.5)[0] - at_start) / 4.0).powi(2);
    assert!(expected > 0.0);
    assert!((env.pdp_error() - expected).abs() < 1e-15);
}

#[test]
fn ranges_that_do_not_fit_the_target_and_bad_times_are_refused() {
    let pdp = [PdpSpec::bounded("dial", (0.0, 4.0), 1.0, "")];
    let wish = [Wish {
        band: (1.0, 3.0),
        mood1: 1.0,
        mood2: 0.0,
    }];
    let target = || TargetTrajectory::generate(2, &pdp, &wish, 10.0).unwrap();
    let plant = || Dial(Moment::Start);
    for spans in [vec![], vec![4.0, 1.0], vec![0.0], vec![f64::NAN]] {
        assert!(
            UserBiased::new(plant(), target(), spans.clone(), TIME).is_err(),
            "{spans:?}"
        );
    }
    for time in [
        EpisodeTime { dt: 0.0, ..TIME },
        EpisodeTime {
            duration: f64::NAN,
            ..TIME
        },
        EpisodeTime {
            settle: -1.0,
            ..TIME
        },
    ] {
        assert!(
            UserBiased::new(plant(), target(), vec![4.0], time).is_err(),
            "{time:?}"
        );
    }
}
