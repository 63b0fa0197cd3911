//! AUC's domains, one module each — the single place that says a domain's PDPs (names, short
//! symbols, ranges, defaults), its physics (the drone swarm, or a DeepMind Control task with
//! dm_control's time limit, control step and rewarded speed), what its simulated user wants
//! and judges, when judging starts, and the velocity commands its behaviour policy follows.
//! Everything else asks a [`Domain`].
//!
//! A fifth domain is a new module with its [`Definition`] and a line in [`Domain::ALL`]; one on
//! a physics the simulator does not know yet also needs that physics (a [`DmcTask`]'s model and
//! reward code in `sim`). [`Domain::new`] takes a definition from outside the registry (a
//! test's toy domain).

use std::fmt;
use std::str::FromStr;

pub use auc_dm_assets::DmcTask;
use auc_ipc::PdpSpec;
use serde::{Deserialize, Serialize};

pub mod cheetah_run;
pub mod dmc;
pub mod drone_swarm;
pub mod quadruped_walk;
pub mod walker_walk;

/// The physics a domain runs on; the simulator builds it from this.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Physics {
    /// The potential-field drone swarm (its layout and gains are the configuration's `[swarm]`).
    Swarm,
    /// A DeepMind Control Suite task.
    Dmc(dmc::DmcPhysics),
}

/// Which PDPs of a state the simulated user judges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watches {
    /// The PDPs the plant ran with (the drone swarm's thresholds and cluster size).
    Applied,
    /// The PDPs measured from the state (the DMC tasks' forward velocity).
    Measured,
}

/// The commands a behaviour policy is trained to follow, and how they are drawn in training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandRange {
    /// Slowest command (m/s).
    pub low: f64,
    /// Fastest command (m/s).
    pub high: f64,
    /// Mean time a command is held before it is re-drawn (s); the holding times are
    /// exponentially distributed.
    pub mean_hold: f64,
    /// Width of the tracking term (m/s).
    pub margin: f64,
}

/// What one PDP's target follows: its band and how it mixes the two moods.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Wish {
    /// The band the target stays in (inside the PDP's range).
    pub band: (f64, f64),
    /// Weight of the first mood (`|w₁| + |w₂| ≤ 1`).
    pub mood1: f64,
    /// Weight of the second mood.
    pub mood2: f64,
}

/// Everything a domain's module says about it.
#[derive(Debug)]
pub struct Definition {
    /// Its name on the command line and in files (`drone-swarm`, `walker-walk`, …).
    pub name: &'static str,
    /// What the simulator builds.
    pub physics: Physics,
    /// The PDPs' short names on the command line, in PDP order (`T_CA`, …; a DMC task's `v`).
    pub symbols: &'static [&'static str],
    /// Its PDPs, given the configured number of drones (which only the swarm's depend on).
    pub pdps: fn(n_drones: usize) -> Vec<PdpSpec>,
    /// What its simulated user judges.
    pub watches: Watches,
    /// Episode time before which the user does not judge and the PDP error is not taken (s): a
    /// DMC task starts from rest, and its first seconds say nothing about the velocity asked.
    pub settle: f64,
    /// How long after the reference asks for a value the user sees it (s): the plant's response
    /// and, for a measured PDP, the user's perception of it. An answer about moment `t` is
    /// about the reference flown at `t − answer_delay` (the learner takes it so).
    pub answer_delay: f64,
    /// The velocity commands its behaviour policy is trained to follow (the DMC tasks).
    pub commands: Option<CommandRange>,
    /// What its simulated user wants of each PDP, given the PDPs.
    pub wish: fn(&[PdpSpec]) -> Vec<Wish>,
}

/// A domain of AUC: a handle on its module's [`Definition`].
#[derive(Clone, Copy)]
pub struct Domain(&'static Definition);

impl Domain {
    /// The drone swarm.
    pub const DRONE_SWARM: Self = Self(&drone_swarm::DEFINITION);
    /// DeepMind Control's walker, walk task.
    pub const WALKER_WALK: Self = Self(&walker_walk::DEFINITION);
    /// DeepMind Control's cheetah, run task.
    pub const CHEETAH_RUN: Self = Self(&cheetah_run::DEFINITION);
    /// DeepMind Control's quadruped, walk task.
    pub const QUADRUPED_WALK: Self = Self(&quadruped_walk::DEFINITION);

    /// Every domain, in the order of the thesis's tables.
    pub const ALL: [Self; 4] = [
        Self::DRONE_SWARM,
        Self::WALKER_WALK,
        Self::CHEETAH_RUN,
        Self::QUADRUPED_WALK,
    ];

    /// A domain defined outside the registry (it does not parse from its name).
    pub const fn new(definition: &'static Definition) -> Self {
        Self(definition)
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        self.0.name
    }

    /// Its module's definition.
    pub fn definition(self) -> &'static Definition {
        self.0
    }

    /// What the simulator builds.
    pub fn physics(self) -> Physics {
        self.0.physics
    }

    /// The DeepMind Control task it runs, if it is one.
    pub fn dmc(self) -> Option<dmc::DmcPhysics> {
        match self.0.physics {
            Physics::Dmc(dmc) => Some(dmc),
            Physics::Swarm => None,
        }
    }

    /// Whether it is the drone swarm.
    pub fn is_swarm(self) -> bool {
        self.0.physics == Physics::Swarm
    }

    /// Its PDPs, for a swarm of `n_drones` (ignored by the others).
    pub fn pdps(self, n_drones: usize) -> Vec<PdpSpec> {
        (self.0.pdps)(n_drones)
    }

    /// PDP `index`'s short name on the command line, if it has one.
    pub fn symbol(self, index: usize) -> Option<&'static str> {
        self.0.symbols.get(index).copied()
    }

    /// What its simulated user judges.
    pub fn watches(self) -> Watches {
        self.0.watches
    }

    /// When judging starts (s into the episode).
    pub fn settle(self) -> f64 {
        self.0.settle
    }

    /// How long after the reference asks for a value the user sees it (s).
    pub fn answer_delay(self) -> f64 {
        self.0.answer_delay
    }

    /// The commands its behaviour policy follows, if it has one.
    pub fn commands(self) -> Option<CommandRange> {
        self.0.commands
    }

    /// What its simulated user wants of each of `pdps`.
    pub fn wish(self, pdps: &[PdpSpec]) -> Vec<Wish> {
        (self.0.wish)(pdps)
    }
}

impl PartialEq for Domain {
    fn eq(&self, other: &Self) -> bool {
        self.name() == other.name()
    }
}

impl Eq for Domain {}

impl std::hash::Hash for Domain {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.name().hash(state);
    }
}

impl fmt::Debug for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Domain({})", self.name())
    }
}

impl fmt::Display for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no domain's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown domain '{name}'; known domains: {known}")]
pub struct UnknownDomain {
    /// The name given.
    pub name: String,
    /// The known domains, comma-separated.
    pub known: String,
}

impl FromStr for Domain {
    type Err = UnknownDomain;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| UnknownDomain {
                name: s.into(),
                known: Self::ALL.map(Self::name).join(", "),
            })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    #[test]
    fn every_domain_parses_from_its_name() {
        for domain in Domain::ALL {
            assert_eq!(domain.name().parse::<Domain>().unwrap(), domain);
        }
    }

    #[test]
    fn an_unknown_domain_is_refused_with_the_known_ones_listed() {
        let message = "walker-run".parse::<Domain>().unwrap_err().to_string();
        assert!(message.contains("'walker-run'"), "{message}");
        assert!(
            message.contains("drone-swarm, walker-walk, cheetah-run, quadruped-walk"),
            "{message}"
        );
    }

    #[test]
    fn every_pdp_has_a_short_name_and_every_wish_stays_inside_its_pdps_range() {
        for domain in Domain::ALL {
            let pdps = domain.pdps(12);
            assert_eq!(domain.definition().symbols.len(), pdps.len(), "{domain}");
            let wishes = domain.wish(&pdps);
            assert_eq!(wishes.len(), pdps.len(), "{domain}");
            for (wish, pdp) in wishes.iter().zip(&pdps) {
                assert!(
                    pdp.low <= wish.band.0 && wish.band.0 < wish.band.1 && wish.band.1 <= pdp.high,
                    "{domain}: {wish:?} outside {pdp:?}"
                );
                assert!(wish.mood1.abs() + wish.mood2.abs() <= 1.0, "{domain}");
            }
            // A behaviour policy's commands are the velocity PDP's range.
            if let Some(commands) = domain.commands() {
                assert_eq!((pdps[0].low, pdps[0].high), (commands.low, commands.high));
            }
        }
    }
}
