//! A shield on the drone swarm: within a margin of a collision, every applied PDP is at least
//! its default, for a while. On the swarm each PDP is monotone in safety — a larger attraction
//! threshold pulls less, larger repulsion thresholds and a larger local cluster repel more — and
//! the default PDPs fly clear of every collision, so raising each applied PDP to its default
//! where the swarm comes close keeps it no less safe than the defaults, whatever the reference.
//!
//! It changes what is applied, not the reference: the user, who judges the PDPs as applied,
//! answers about the shield's values where it acted, so the learner must take those answers
//! relative to what was applied (`LearnerNode::relative_to_applied`), not to its reference.

use auc_ipc::message::SimState;
use auc_ipc::{SettingError, setting};
use serde::{Deserialize, Serialize};

use crate::ControllerError;
use crate::schedule::ReferenceSegment;
use crate::tracking::Tracking;

/// When the shield acts, and for how long.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShieldSettings {
    /// Whether it acts at all (on by default; `enabled = false` flies the reference as the
    /// controller tracks it, however close the swarm comes).
    pub enabled: bool,
    /// The drone–drone clearance (m) under which it acts.
    pub agents: f64,
    /// The drone–obstacle clearance (m) under which it acts.
    pub obstacles: f64,
    /// Episode time (s) it keeps acting after the last state under a margin.
    pub hold: f64,
}

/// Chosen on the tuning users (swarm, seeds 2000–2009; `docs/notes/convergence.md`): the
/// default PDPs fly a closest drone–drone clearance of 0.07–0.09 m, so margins under it leave
/// them alone; 0.03 / 0.05 m left 2 colliding pair-steps on one user, 0.045 / 0.08 m none.
impl Default for ShieldSettings {
    fn default() -> Self {
        Self {
            enabled: true,
            agents: 0.045,
            obstacles: 0.08,
            hold: 1.0,
        }
    }
}

impl ShieldSettings {
    /// Checks the section (keys relative to `[safety.shield]`).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        setting::non_negative("agents", self.agents)?;
        setting::non_negative("obstacles", self.obstacles)?;
        setting::non_negative("hold", self.hold)
    }
}

/// A [`Tracking`] whose applied PDPs are raised to `floor` for [`ShieldSettings::hold`] seconds
/// after any state within a margin of a collision. For the swarm, whose action is its PDP
/// vector: the action is the shielded PDPs.
pub struct Shielded {
    inner: Box<dyn Tracking>,
    floor: Vec<f64>,
    settings: ShieldSettings,
    until: Option<f64>,
    acted: u64,
}

impl std::fmt::Debug for Shielded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shielded")
            .field("floor", &self.floor)
            .field("settings", &self.settings)
            .field("until", &self.until)
            .field("acted", &self.acted)
            .finish_non_exhaustive()
    }
}

impl Shielded {
    /// `inner` shielded: within the margins, each applied PDP at least its entry of `floor`.
    ///
    /// # Errors
    /// Settings that cannot be used, a floor that is not finite.
    pub fn new(
        inner: Box<dyn Tracking>,
        floor: Vec<f64>,
        settings: ShieldSettings,
    ) -> Result<Self, ControllerError> {
        settings.validate()?;
        if let Some(bad) = floor.iter().find(|v| !v.is_finite()) {
            return Err(ControllerError::Shape(format!(
                "the shield's floor must be finite, not {bad}"
            )));
        }
        Ok(Self {
            inner,
            floor,
            settings,
            until: None,
            acted: 0,
        })
    }

    /// Control steps it has acted on.
    pub fn acted(&self) -> u64 {
        self.acted
    }
}

impl Tracking for Shielded {
    fn start_episode(&mut self) {
        self.until = None;
        self.inner.start_episode();
    }

    fn act(
        &mut self,
        state: &SimState,
        segment: &ReferenceSegment,
    ) -> Result<(Vec<f64>, Vec<f64>), ControllerError> {
        let close = self.settings.enabled
            && (state.min_agent_distance < self.settings.agents
                || state.min_obstacle_distance < self.settings.obstacles);
        if close {
            self.until = Some(state.time + self.settings.hold);
        }
        let (action, pdps) = self.inner.act(state, segment)?;
        if !self.until.is_some_and(|until| state.time <= until) {
            return Ok((action, pdps));
        }
        if pdps.len() != self.floor.len() {
            return Err(ControllerError::Shape(format!(
                "the shield's floor has {} PDPs, the tracking applies {}",
                self.floor.len(),
                pdps.len()
            )));
        }
        self.acted += 1;
        let shielded: Vec<f64> = pdps
            .iter()
            .zip(&self.floor)
            .map(|(p, f)| p.max(*f))
            .collect();
        Ok((shielded.clone(), shielded))
    }

    fn shielded_steps(&self) -> u64 {
        self.acted
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tracking::ReferenceFollower;
    use auc_ipc::pdp::PdpSpec;

    fn state(time: f64, agents: f64) -> SimState {
        let mut s = SimState::new(1, (0, 0, time), &[0.0], (&[0.0, 0.0], &[0.0, 0.0])).unwrap();
        s.min_agent_distance = agents;
        s.min_obstacle_distance = 1.0;
        s
    }

    #[test]
    fn within_a_margin_the_applied_pdps_are_raised_to_the_floor_for_the_hold_and_no_longer() {
        let specs = vec![
            PdpSpec::bounded("a", (0.0, 1.0), 0.5, "m"),
            PdpSpec::bounded("b", (0.0, 1.0), 0.5, "m"),
        ];
        let inner = Box::new(ReferenceFollower::new(specs));
        let settings = ShieldSettings {
            agents: 0.03,
            obstacles: 0.05,
            ..ShieldSettings::default()
        };
        let mut shield = Shielded::new(inner, vec![0.5, 0.5], settings).unwrap();
        let segment = ReferenceSegment {
            start: 0.0,
            end: 10.0,
            pdps: vec![0.2, 0.8],
        };
        // Clear of everything: the reference as it is.
        let (action, pdps) = shield.act(&state(0.0, 0.5), &segment).unwrap();
        assert_eq!((action, pdps), (vec![0.2, 0.8], vec![0.2, 0.8]));
        // Close: the low PDP raised to the floor, the high one kept.
        let (action, pdps) = shield.act(&state(1.0, 0.01), &segment).unwrap();
        assert_eq!((action, pdps), (vec![0.5, 0.8], vec![0.5, 0.8]));
        // Clear again, within the hold: still raised; after it, not.
        assert_eq!(
            shield.act(&state(1.9, 0.5), &segment).unwrap().1,
            vec![0.5, 0.8]
        );
        assert_eq!(
            shield.act(&state(2.1, 0.5), &segment).unwrap().1,
            vec![0.2, 0.8]
        );
        assert_eq!(shield.acted(), 2);
        // A new episode forgets the hold.
        shield.act(&state(3.0, 0.0), &segment).unwrap();
        shield.start_episode();
        assert_eq!(
            shield.act(&state(3.1, 0.5), &segment).unwrap().1,
            vec![0.2, 0.8]
        );
        // Turned off, it never acts, however close the swarm comes.
        let specs = vec![
            PdpSpec::bounded("a", (0.0, 1.0), 0.5, "m"),
            PdpSpec::bounded("b", (0.0, 1.0), 0.5, "m"),
        ];
        let off = ShieldSettings {
            enabled: false,
            ..settings
        };
        let mut off =
            Shielded::new(Box::new(ReferenceFollower::new(specs)), vec![0.5, 0.5], off).unwrap();
        assert_eq!(
            off.act(&state(0.0, 0.0), &segment).unwrap().1,
            vec![0.2, 0.8]
        );
        assert_eq!(off.acted(), 0);
        // A floor of the wrong length is an error named as such.
        let inner = Box::new(ReferenceFollower::new(vec![PdpSpec::bounded(
            "a",
            (0.0, 1.0),
            0.5,
            "m",
        )]));
        let mut wrong = Shielded::new(inner, vec![0.5, 0.5], settings).unwrap();
        let one = ReferenceSegment {
            start: 0.0,
            end: 1.0,
            pdps: vec![0.2],
        };
        let e = wrong.act(&state(0.0, 0.0), &one).unwrap_err();
        assert!(e.to_string().contains("floor"), "{e}");
        assert!(
            Shielded::new(
                Box::new(ReferenceFollower::new(vec![])),
                vec![f64::NAN],
                settings
            )
            .is_err()
        );
    }
}
