//! Building a domain's environment from its physics.

use auc_dm_assets::Layout;
use auc_domains::{Domain, Physics};

use crate::dmc::DmcEnv;
use crate::swarm::{SwarmConfig, SwarmEnv};
use crate::{Env, SimError};

/// Builds `domain`'s environment: a DMC task's model from `layout`, the swarm from `swarm`.
///
/// # Errors
/// See [`DmcEnv::new`] and [`SwarmEnv::new`].
pub fn make_env(
    domain: Domain,
    layout: &Layout,
    swarm: &SwarmConfig,
) -> Result<Box<dyn Env>, SimError> {
    Ok(match domain.physics() {
        Physics::Swarm => Box::new(SwarmEnv::new(swarm.clone())?),
        Physics::Dmc(_) => Box::new(DmcEnv::new(domain, layout)?),
    })
}
