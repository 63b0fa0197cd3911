//! The messages the pipeline's processes exchange: fixed-size `#[repr(C)]` payloads that cross
//! shared memory as they are (iceoryx2's `ZeroCopySend`, each with an explicit type name), and
//! the checks every receiver applies before acting on one.
//!
//! | message | from → to | when |
//! |---|---|---|
//! | [`Hello`] | every node → all | on start: role, protocol version |
//! | [`SimState`] | simulator → controller, learner, clients | every control step |
//! | [`Command`] | controller → simulator | every control step |
//! | [`Reference`] | learner → controller, clients | after feedback is fitted |
//! | [`Feedback`] | users and clients → learner | at moments they pick |
//! | [`Control`] | coordinator → all | start / reset / stop an episode, pause |
//! | [`Ack`] | learner → users and clients | for every feedback message: taken in or refused |
//! | [`Tally`] | learner → coordinator | once an episode's feedback is in: what it took in |
//! | [`Request`] | clients → coordinator | pause or resume the run |
//! | [`Safe`] | controller → learner | with safety on: `p_safe` at the anchor states it answers |
//! | [`Poses`] | simulator → clients | with every state: the moving geoms' poses, to draw the robot |
//!
//! Vectors are stored in arrays of a fixed capacity with their length beside them; entries past
//! the length are zero.

use iceoryx2::prelude::ZeroCopySend;

/// The protocol every node speaks; a message of another version is refused.
pub const PROTOCOL_VERSION: u32 = 2;
/// The widest observation a [`SimState`] carries (a swarm of 40 drones, 4 numbers each).
pub const MAX_OBSERVATION: usize = 160;
/// The widest action a [`Command`] carries.
pub const MAX_ACTION: usize = 32;
/// The most PDPs a domain may have.
pub const MAX_PDPS: usize = 8;
/// The most knots of a [`Reference`].
pub const MAX_KNOTS: usize = 128;
/// The most moving geoms a [`Poses`] carries (a swarm of 40 drones; a DMC body's few dozen).
pub const MAX_GEOMS: usize = 64;

/// Why a received message was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum MessageError {
    /// A [`Hello`] or message of another protocol version.
    #[error("protocol version {got}, this node speaks {expected}")]
    Protocol {
        /// What the message said.
        got: u32,
        /// What this node speaks.
        expected: u32,
    },
    /// A message of another run.
    #[error("run {got}, this node serves run {expected}")]
    OtherRun {
        /// The message's run.
        got: u64,
        /// This node's run.
        expected: u64,
    },
    /// A length field beyond its capacity or not the one the run's domain has.
    #[error("{field} = {got}, expected {expected}")]
    Length {
        /// The field.
        field: &'static str,
        /// Its value.
        got: u64,
        /// What it must be (or at most, for capacities).
        expected: u64,
    },
    /// A NaN or infinity.
    #[error("{field}[{index}] = {value} is not finite")]
    NotFinite {
        /// The field.
        field: &'static str,
        /// The entry.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// A feedback entry naming a PDP the domain does not have.
    #[error("feedback names PDP {index}; the domain has {pdps}")]
    UnknownPdp {
        /// The PDP index.
        index: usize,
        /// How many the domain has.
        pdps: usize,
    },
    /// A value outside its range.
    #[error("{field} = {value} is outside [{low}, {high}]")]
    OutOfRange {
        /// The field.
        field: String,
        /// Its value.
        value: f64,
        /// Lower bound.
        low: f64,
        /// Upper bound.
        high: f64,
    },
    /// A code (a preference, a control command) no variant has.
    #[error("{field} = {code} is not a known code")]
    UnknownCode {
        /// The field.
        field: &'static str,
        /// The code.
        code: u32,
    },
    /// A message whose sequence number is not after the last one from its source (a repeat, or
    /// out of order).
    #[error("sequence {got} from source {source_id}, expected at least {expected}")]
    Sequence {
        /// The sender.
        source_id: u64,
        /// The message's sequence number.
        got: u64,
        /// The smallest acceptable.
        expected: u64,
    },
}

/// What a node knows of its run's domain: enough to check every message it receives (and what
/// a client reads of the run from its registry entry).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunDomain {
    /// The PDPs.
    pub specs: Vec<crate::PdpSpec>,
    /// Observation width.
    pub observation_dim: usize,
    /// Action width.
    pub action_dim: usize,
    /// Episode length (s).
    pub duration: f64,
}

impl RunDomain {
    /// What a receiver of run `run_id` expects.
    pub fn expect(&self, run_id: u64) -> Expect<'_> {
        Expect {
            run_id,
            pdps: &self.specs,
            observation_dim: self.observation_dim,
            action_dim: self.action_dim,
            episode_duration: self.duration,
        }
    }
}

/// What a receiver expects of the messages of its run.
#[derive(Debug, Clone, PartialEq)]
pub struct Expect<'a> {
    /// The run.
    pub run_id: u64,
    /// The domain's PDPs.
    pub pdps: &'a [crate::PdpSpec],
    /// The domain's observation width.
    pub observation_dim: usize,
    /// The domain's action width.
    pub action_dim: usize,
    /// The episode's length (s): times lie in `[0, episode_duration]`.
    pub episode_duration: f64,
}

fn same_run(got: u64, expect: &Expect<'_>) -> Result<(), MessageError> {
    if got == expect.run_id {
        Ok(())
    } else {
        Err(MessageError::OtherRun {
            got,
            expected: expect.run_id,
        })
    }
}

fn length(field: &'static str, got: u32, expected: usize) -> Result<usize, MessageError> {
    if got as usize == expected {
        Ok(expected)
    } else {
        Err(MessageError::Length {
            field,
            got: u64::from(got),
            expected: expected as u64,
        })
    }
}

fn finite(field: &'static str, values: &[f64]) -> Result<(), MessageError> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(MessageError::NotFinite {
            field,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}

fn time(field: &'static str, t: f64, expect: &Expect<'_>) -> Result<(), MessageError> {
    finite(field, &[t])?;
    if (0.0..=expect.episode_duration).contains(&t) {
        Ok(())
    } else {
        Err(MessageError::OutOfRange {
            field: field.into(),
            value: t,
            low: 0.0,
            high: expect.episode_duration,
        })
    }
}

/// Copies `values` into a zeroed array of capacity `N`.
///
/// # Errors
/// [`MessageError::Length`] when `values` is longer than `N`.
pub fn fill<const N: usize>(field: &'static str, values: &[f64]) -> Result<[f64; N], MessageError> {
    if values.len() > N {
        return Err(MessageError::Length {
            field,
            got: values.len() as u64,
            expected: N as u64,
        });
    }
    let mut out = [0.0; N];
    out[..values.len()].copy_from_slice(values);
    Ok(out)
}

mod control;
mod feedback;
mod poses;
mod reference;
mod safety;
mod state;

pub use control::{Control, ControlKind, Hello, Request, RequestKind, Role};
pub use feedback::{Ack, AckStatus, Direction, Feedback, Preference, Sequences, Tally};
pub use poses::Poses;
pub use reference::{Reference, between_knots};
pub use safety::Safe;
pub use state::{Command, SimState};
