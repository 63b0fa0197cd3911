//! The four domains by name, and building their environments.

use std::fmt;
use std::str::FromStr;

use auc_dm_assets::{DmcTask, Layout};

use crate::dmc::DmcEnv;
use crate::swarm::{self, SwarmConfig, SwarmEnv};
use crate::{Env, SimError};

/// A domain of AUC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Domain {
    /// The potential-field drone swarm.
    DroneSwarm,
    /// A DeepMind Control Suite task.
    Dmc(DmcTask),
}

impl Domain {
    /// All domains, in the order of the thesis's tables.
    pub const ALL: [Self; 4] = [
        Self::DroneSwarm,
        Self::Dmc(DmcTask::WalkerWalk),
        Self::Dmc(DmcTask::CheetahRun),
        Self::Dmc(DmcTask::QuadrupedWalk),
    ];

    /// The domain's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::DroneSwarm => swarm::DOMAIN,
            Self::Dmc(task) => task.name(),
        }
    }

    /// Builds the domain's environment: DMC models from `layout`, the swarm from `swarm`.
    ///
    /// # Errors
    /// See [`DmcEnv::new`] and [`SwarmEnv::new`].
    pub fn make_env(self, layout: &Layout, swarm: &SwarmConfig) -> Result<Box<dyn Env>, SimError> {
        Ok(match self {
            Self::DroneSwarm => Box::new(SwarmEnv::new(swarm.clone())?),
            Self::Dmc(task) => Box::new(DmcEnv::new(task, layout)?),
        })
    }
}

impl fmt::Display for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Domain {
    type Err = SimError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|d| d.name() == s)
            .ok_or_else(|| SimError::UnknownDomain {
                name: s.into(),
                known: Self::ALL.map(Self::name).join(", "),
            })
    }
}

#[cfg(test)]
mod tests {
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
}
