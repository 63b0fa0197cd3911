//! What turns the reference segment under way into a command (thesis §3.1, Fig. 3.3), per
//! domain:
//!
//! * [`SwarmMrac`], the drone swarm: per threshold, a scalar MRAC loop on the swarm's
//!   linearised plant ([`crate::swarm_model`]) sets the threshold applied so that the swarm's
//!   *measured* geometry — distance to the local centroid, spacing, obstacle clearance — follows
//!   the segment's value. A loop adapts only while its field acts on the swarm (a clearance
//!   inside the obstacle threshold, a spacing inside the repulsion threshold, a centroid
//!   distance beyond the attraction threshold): elsewhere the geometry does not depend on its
//!   threshold, so it applies the reference as it is and starts afresh when the field engages
//!   again. Adaptation stops while the control sits at a range bound (no wind-up). The cluster
//!   size has no dynamics: the segment's value, rounded.
//! * [`VelocityMrac`], walker, cheetah and quadruped: the committed behaviour policy turns the
//!   observation plus a commanded forward velocity into actuator values, and a scalar MRAC loop
//!   adapts that command so the *measured* forward velocity follows the segment's.
//! * [`ReferenceFollower`]: the segment's PDPs applied as they are (the swarm without adaptation,
//!   for comparison).

use auc_domains::drone_swarm as swarm;
use auc_ipc::message::SimState;
use auc_ipc::{PdpSpec, SettingError, setting};
use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use crate::ControllerError;
use crate::behaviour::scale_action;
use crate::mrac::{AdaptationLaw, AdaptiveController, ReferenceModel};
use crate::sac::policy::Policy;
use crate::schedule::ReferenceSegment;
use crate::swarm_model::{Channel, FieldSlopes};

/// Turns the reference segment under way into a command.
pub trait Tracking {
    /// A new episode starts.
    fn start_episode(&mut self) {}

    /// The action and the PDPs it applies, for `state`, following `segment`.
    ///
    /// # Errors
    /// Whatever the tracking cannot do with the state.
    fn act(
        &mut self,
        state: &SimState,
        segment: &ReferenceSegment,
    ) -> Result<(Vec<f64>, Vec<f64>), ControllerError>;

    /// Control steps a shield in this tracking has acted on so far (0 where there is none).
    fn shielded_steps(&self) -> u64 {
        0
    }
}

/// `v` clamped into `spec`'s range, rounded for an integer PDP.
fn in_range(v: f64, spec: &PdpSpec) -> f64 {
    let v = v.clamp(spec.low, spec.high);
    if spec.integer { v.round() } else { v }
}

/// Applies the segment's PDPs as the action (clamped into each PDP's range, integer PDPs
/// rounded): the drone swarm's action is its PDP vector.
#[derive(Debug, Clone)]
pub struct ReferenceFollower {
    specs: Vec<PdpSpec>,
}

impl ReferenceFollower {
    /// A follower for PDPs `specs`.
    pub fn new(specs: Vec<PdpSpec>) -> Self {
        Self { specs }
    }
}

impl Tracking for ReferenceFollower {
    fn act(
        &mut self,
        _state: &SimState,
        segment: &ReferenceSegment,
    ) -> Result<(Vec<f64>, Vec<f64>), ControllerError> {
        let pdps: Vec<f64> = segment
            .pdps
            .iter()
            .zip(&self.specs)
            .map(|(v, spec)| in_range(*v, spec))
            .collect();
        Ok((pdps.clone(), pdps))
    }
}

/// One scalar adaptive loop: the measured quantity `s` follows the reference `r` through the
/// control `u`, clamped into `[low, high]`; the gains freeze while `u` is held at a bound.
#[derive(Debug, Clone)]
struct ScalarLoop {
    law: AdaptationLaw,
    controller: Option<AdaptiveController>,
}

impl ScalarLoop {
    fn new(gamma: f64) -> Self {
        Self {
            law: AdaptationLaw::scalar(gamma, 1.0),
            controller: None,
        }
    }

    fn reset(&mut self) {
        self.controller = None;
    }

    /// The control for the next interval of `dt`, under the reference model `model`.
    fn control(
        &mut self,
        model: ReferenceModel,
        (s, r, dt): (f64, f64, f64),
        (low, high): (f64, f64),
    ) -> Result<f64, ControllerError> {
        let controller = match &mut self.controller {
            Some(c) => {
                c.model = model;
                c
            }
            slot => slot.insert(AdaptiveController::new(
                model,
                self.law.clone(),
                DVector::from_element(1, s),
            )?),
        };
        let gains = (controller.phi1.clone(), controller.phi2.clone());
        let u = controller.update(
            &DVector::from_element(1, s),
            &DVector::from_element(1, r),
            dt,
        )?[0];
        if u < low || u > high {
            (controller.phi1, controller.phi2) = gains;
        }
        Ok(u.clamp(low, high))
    }
}

/// The settings of the swarm's adaptive loops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwarmMracSettings {
    /// The fields' slopes (the reference models' rates).
    pub slopes: FieldSlopes,
    /// Adaptation gain γ.
    pub gamma: f64,
    /// How far outside a threshold a field still counts as acting (m).
    pub engage_margin: f64,
    /// The control interval (s).
    pub dt: f64,
    /// Which of `T_CA`, `T_CR`, `T_OR` are adapted; the others apply the reference as it is.
    pub adapted: [bool; 3],
}

/// MRAC on the swarm's thresholds (see the module's description).
#[derive(Debug, Clone)]
pub struct SwarmMrac {
    specs: Vec<PdpSpec>,
    settings: SwarmMracSettings,
    loops: [ScalarLoop; 3],
    applied: Option<[f64; 3]>,
}

const CHANNELS: [Channel; 3] = [
    Channel::CentroidAttraction,
    Channel::CentroidRepulsion,
    Channel::ObstacleRepulsion,
];

impl SwarmMrac {
    /// The loops for the swarm's PDPs `specs`.
    ///
    /// # Errors
    /// [`ControllerError::Mismatch`] for specs that are not the swarm's four,
    /// [`ControllerError::Setting`] for settings that are not positive and finite.
    pub fn new(specs: Vec<PdpSpec>, settings: SwarmMracSettings) -> Result<Self, ControllerError> {
        if specs.len() != swarm::COUNT {
            return Err(ControllerError::Mismatch {
                what: "the swarm's PDPs for its MRAC",
                expected: swarm::COUNT,
                got: specs.len(),
            });
        }
        setting::positive("gamma", settings.gamma)?;
        setting::positive("dt", settings.dt)?;
        setting::non_negative("engage_margin", settings.engage_margin)?;
        Ok(Self {
            specs,
            loops: std::array::from_fn(|_| ScalarLoop::new(settings.gamma)),
            settings,
            applied: None,
        })
    }

    /// Whether `channel`'s field acts on the swarm with `measured` under threshold `applied`.
    fn engaged(&self, channel: Channel, measured: f64, applied: f64) -> bool {
        let margin = self.settings.engage_margin;
        match channel {
            Channel::CentroidAttraction => measured > applied - margin,
            Channel::CentroidRepulsion | Channel::ObstacleRepulsion => measured < applied + margin,
        }
    }
}

impl Tracking for SwarmMrac {
    fn start_episode(&mut self) {
        self.applied = None;
        for l in &mut self.loops {
            l.reset();
        }
    }

    fn act(
        &mut self,
        state: &SimState,
        segment: &ReferenceSegment,
    ) -> Result<(Vec<f64>, Vec<f64>), ControllerError> {
        let reference: Vec<f64> = segment
            .pdps
            .iter()
            .zip(&self.specs)
            .map(|(v, spec)| in_range(*v, spec))
            .collect();
        if reference.len() != swarm::COUNT || state.measured_pdps().len() != swarm::COUNT {
            return Err(ControllerError::Shape(
                "the swarm's MRAC needs four reference and four measured PDPs".into(),
            ));
        }
        let thresholds = [reference[0], reference[1], reference[2]];
        let previous = self.applied.unwrap_or(thresholds);
        let mut applied = thresholds;
        for (k, channel) in CHANNELS.into_iter().enumerate() {
            let i = channel.pdp();
            let (s, r) = (state.measured_pdps()[i], reference[i]);
            if self.settings.adapted[k] && self.engaged(channel, s, previous[k]) {
                let model = self.settings.slopes.reference_model(channel, thresholds);
                let spec = &self.specs[i];
                applied[k] = self.loops[k].control(
                    model,
                    (s, r, self.settings.dt),
                    (spec.low, spec.high),
                )?;
            } else {
                self.loops[k].reset();
            }
        }
        self.applied = Some(applied);
        let mut pdps = reference;
        for (k, channel) in CHANNELS.into_iter().enumerate() {
            pdps[channel.pdp()] = applied[k];
        }
        Ok((pdps.clone(), pdps))
    }
}

/// The settings of the velocity loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VelocitySettings {
    /// The rate of the reference model `v̇m = −a vm + a r` (1/s): how fast the commanded
    /// velocity is to be reached.
    pub rate: f64,
    /// Adaptation gain γ.
    pub gamma: f64,
    /// The commands the policy was trained on (m/s): the adapted command stays inside.
    pub command_range: (f64, f64),
    /// The control interval (s).
    pub dt: f64,
    /// Adapt the command (MRAC); otherwise command the reference velocity as it is.
    pub adapt: bool,
    /// How far the adapted command may move from the reference (m/s): a walker that has
    /// fallen cannot be commanded out of it, and a loop that could command anything would
    /// drive it to the range's top.
    pub authority: f64,
    /// Time constant of the filter on the measured velocity the loop sees (s): a stride's
    /// swing is not a tracking error.
    pub filter: f64,
    /// Episode time before which the loop does not adapt (s): a robot getting going from rest
    /// is slow whatever it is commanded, and a loop adapting to that commands it into a fall.
    pub settle: f64,
}

/// The behaviour policy with an MRAC-adapted velocity command (see the module's description).
pub struct VelocityMrac {
    policy: Policy,
    action_bounds: Vec<(f64, f64)>,
    settings: VelocitySettings,
    speed: ScalarLoop,
    /// The filtered measured velocity and the time it is for.
    filtered: Option<(f64, f64)>,
}

impl std::fmt::Debug for VelocityMrac {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VelocityMrac")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl VelocityMrac {
    /// The loop around `policy` (observation: the plant's plus the command; actions in
    /// `[-1, 1]` mapped onto `action_bounds`).
    ///
    /// # Errors
    /// [`ControllerError::Mismatch`] for a policy whose action width is not the plant's,
    /// [`ControllerError::Setting`] for settings that are not positive and finite.
    pub fn new(
        policy: Policy,
        action_bounds: Vec<(f64, f64)>,
        settings: VelocitySettings,
    ) -> Result<Self, ControllerError> {
        if policy.dims().1 != action_bounds.len() {
            return Err(ControllerError::Mismatch {
                what: "the plant's actuators the behaviour policy acts on",
                expected: action_bounds.len(),
                got: policy.dims().1,
            });
        }
        let (low, high) = settings.command_range;
        setting::positive("rate", settings.rate)?;
        setting::positive("gamma", settings.gamma)?;
        setting::positive("dt", settings.dt)?;
        setting::positive("authority", settings.authority)?;
        setting::non_negative("filter", settings.filter)?;
        setting::non_negative("settle", settings.settle)?;
        if !(low.is_finite() && high.is_finite() && low < high) {
            return Err(SettingError::new(
                "command_range",
                format!("[{low}, {high}]"),
                "must be a finite range, low < high",
            )
            .into());
        }
        Ok(Self {
            policy,
            action_bounds,
            speed: ScalarLoop::new(settings.gamma),
            settings,
            filtered: None,
        })
    }
}

impl Tracking for VelocityMrac {
    fn start_episode(&mut self) {
        self.speed.reset();
        self.filtered = None;
    }

    fn act(
        &mut self,
        state: &SimState,
        segment: &ReferenceSegment,
    ) -> Result<(Vec<f64>, Vec<f64>), ControllerError> {
        let (Some(&measured), Some(&wanted)) =
            (state.measured_pdps().first(), segment.pdps.first())
        else {
            return Err(ControllerError::Shape(
                "the velocity loop needs one measured and one reference velocity".into(),
            ));
        };
        let s = &self.settings;
        let measured = match self.filtered {
            Some((t, v)) if state.time > t => {
                let w = (state.time - t) / (s.filter + state.time - t);
                v + w * (measured - v)
            }
            _ => measured,
        };
        self.filtered = Some((state.time, measured));
        let command = if s.adapt && state.time >= s.settle {
            let low = s.command_range.0.max(wanted - s.authority);
            let high = s.command_range.1.min(wanted + s.authority);
            self.speed.control(
                ReferenceModel::scalar(s.rate, s.rate),
                (measured, wanted, s.dt),
                (low.min(high), high.max(low)),
            )?
        } else {
            wanted.clamp(s.command_range.0, s.command_range.1)
        };
        let mut obs = state.observation().to_vec();
        obs.push(command);
        let action = scale_action(&self.policy.act(&obs)?, &self.action_bounds);
        Ok((action, vec![command]))
    }
}

/// Which tracking the controller node uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrackingKind {
    /// MRAC: [`SwarmMrac`] for the swarm, [`VelocityMrac`] for the DMC tasks.
    Mrac,
    /// The swarm's reference applied as it is ([`ReferenceFollower`]); the DMC tasks' policy
    /// commanded the reference velocity as it is.
    Reference,
}

/// The controller node's `[controller]` settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// `"mrac"` or `"reference"`.
    pub tracking: TrackingKind,
    /// The swarm loops' adaptation gain γ.
    pub swarm_gamma: f64,
    /// How far outside a threshold the swarm's field still counts as acting (m).
    pub engage_margin: f64,
    /// Adapt `T_CA` (MRAC on the mean distance to the local centroid).
    pub adapt_attractive_centroid: bool,
    /// Adapt `T_CR` (MRAC on the mean spacing).
    pub adapt_repulsive_centroid: bool,
    /// Adapt `T_OR` (MRAC on the smallest obstacle clearance).
    pub adapt_repulsive_obstacle: bool,
    /// The velocity reference model's rate (1/s).
    pub velocity_rate: f64,
    /// The velocity loop's adaptation gain γ.
    pub velocity_gamma: f64,
    /// How far the adapted velocity command may move from the reference (m/s).
    pub velocity_authority: f64,
    /// Time constant of the filter on the measured velocity (s).
    pub velocity_filter: f64,
    /// The shortest reference segment (s).
    pub min_segment: f64,
    /// How far the reference must move (in any PDP) to start a new segment.
    pub segment_tolerance: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self {
            tracking: TrackingKind::Mrac,
            swarm_gamma: 2.0,
            engage_margin: 0.1,
            // Off by default, measured (README, "The pipeline"): of the swarm's geometry only
            // the spacing settles where its threshold is (the centroid distance follows the
            // spacing; the obstacle field's bounded push cannot hold a clearance the goal pulls
            // through, so those two loops drive their thresholds to a bound), and even the
            // spacing loop, moving the applied T_CR away from the reference the user judges,
            // left a larger PDP error and more collisions than applying the reference.
            adapt_attractive_centroid: false,
            adapt_repulsive_centroid: false,
            adapt_repulsive_obstacle: false,
            velocity_rate: 1.0,
            velocity_gamma: 0.5,
            velocity_authority: 0.5,
            velocity_filter: 0.25,
            min_segment: 1.0,
            segment_tolerance: 0.05,
        }
    }
}

impl TrackingConfig {
    /// Checks every setting.
    ///
    /// # Errors
    /// The first setting that cannot be used, named by its key.
    pub fn validate(&self) -> Result<(), SettingError> {
        setting::positive("swarm_gamma", self.swarm_gamma)?;
        setting::non_negative("engage_margin", self.engage_margin)?;
        setting::positive("velocity_rate", self.velocity_rate)?;
        setting::positive("velocity_gamma", self.velocity_gamma)?;
        setting::positive("velocity_authority", self.velocity_authority)?;
        setting::non_negative("velocity_filter", self.velocity_filter)?;
        setting::positive("min_segment", self.min_segment)?;
        setting::non_negative("segment_tolerance", self.segment_tolerance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(time: f64, measured: &[f64], observation: &[f64]) -> SimState {
        SimState::new(1, (0, 0, time), observation, (measured, measured)).unwrap()
    }

    fn swarm(adapted: [bool; 3]) -> SwarmMrac {
        SwarmMrac::new(
            swarm::specs(6),
            SwarmMracSettings {
                slopes: FieldSlopes {
                    centroid_attraction: 0.8,
                    centroid_repulsion: 4.0,
                    centroid_length: 0.5,
                    obstacle: 4.0,
                    obstacle_length: 0.5,
                },
                gamma: 2.0,
                engage_margin: 0.1,
                dt: 0.05,
                adapted,
            },
        )
        .unwrap()
    }

    fn segment(pdps: &[f64]) -> ReferenceSegment {
        ReferenceSegment {
            start: 0.0,
            end: 10.0,
            pdps: pdps.to_vec(),
        }
    }

    #[test]
    fn a_swarm_spacing_held_under_its_reference_raises_the_applied_threshold() {
        let mut sut = swarm([false, true, false]);
        let reference = segment(&[1.0, 0.8, 1.0, 3.4]);
        // The swarm is squeezed (spacing 0.6 under a threshold of 0.8): the repulsion acts, and
        // the loop raises the threshold it applies until the spacing would follow.
        let mut applied = Vec::new();
        for k in 0..200 {
            let (action, pdps) = sut
                .act(
                    &state(k as f64 * 0.05, &[0.5, 0.6, 3.0, 3.0], &[]),
                    &reference,
                )
                .unwrap();
            assert_eq!(action, pdps);
            applied.push(pdps);
        }
        let last = applied.last().unwrap();
        assert!(last[1] > 0.85, "T_CR applied {}", last[1]);
        assert!(applied.windows(2).all(|w| w[1][1] >= w[0][1] - 1e-12));
        // The loops not adapted apply the reference; the cluster size is rounded.
        assert_eq!((last[0], last[2], last[3]), (1.0, 1.0, 3.0));
        // Held long enough, the control reaches the range's top and stays there, not beyond.
        for k in 200..20_000 {
            let (_, pdps) = sut
                .act(
                    &state(k as f64 * 0.05, &[0.5, 0.6, 3.0, 3.0], &[]),
                    &reference,
                )
                .unwrap();
            assert!(pdps[1] <= 2.0);
        }
    }

    #[test]
    fn a_swarm_loop_whose_field_does_not_act_applies_the_reference() {
        let mut sut = swarm([true, true, true]);
        let reference = segment(&[1.0, 0.8, 0.5, 4.0]);
        // Spacing 1.5 beyond T_CR, clearance 2.5 beyond T_OR, centroid distance 0.4 inside T_CA:
        // no field acts, so nothing is adapted.
        for k in 0..100 {
            let (_, pdps) = sut
                .act(
                    &state(k as f64 * 0.05, &[0.4, 1.5, 2.5, 4.0], &[]),
                    &reference,
                )
                .unwrap();
            assert_eq!(pdps, vec![1.0, 0.8, 0.5, 4.0]);
        }
        assert!(sut.act(&state(0.0, &[0.4, 1.5], &[]), &reference).is_err());
    }

    #[test]
    fn bad_settings_are_refused() {
        let mut settings = swarm([true; 3]).settings;
        settings.gamma = f64::NAN;
        assert!(SwarmMrac::new(swarm::specs(6), settings).is_err());
        settings.gamma = 1.0;
        assert!(SwarmMrac::new(swarm::specs(6)[..3].to_vec(), settings).is_err());
        assert!(TrackingConfig::default().validate().is_ok());
        let bad = TrackingConfig {
            velocity_rate: 0.0,
            ..TrackingConfig::default()
        };
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "velocity_rate = 0: must be a positive finite number"
        );
    }
}
