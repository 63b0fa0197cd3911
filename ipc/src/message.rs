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

/// Where time `t` falls among knot `times` (ascending, at least two): the knots `k − 1` and `k`
/// on either side and the weight `w` of knot `k`, so that a value there is
/// `(1 − w)·v[k − 1] + w·v[k]` — held at the first and last knots beyond them.
pub fn between_knots(times: &[f64], t: f64) -> (usize, usize, f64) {
    let k = times
        .partition_point(|&x| x <= t)
        .clamp(1, times.len().max(2) - 1);
    let (t0, t1) = (times[k - 1], times[k]);
    (k - 1, k, ((t - t0) / (t1 - t0)).clamp(0.0, 1.0))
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

/// A node's greeting: who it is and which protocol it speaks.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Hello")]
pub struct Hello {
    /// [`PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// [`Role`] code of the sender.
    pub role: u32,
    /// The run.
    pub run_id: u64,
    /// The sender's process id.
    pub pid: u32,
    /// Padding (zero).
    pub reserved: u32,
}

/// Who a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Role {
    /// The coordinator.
    Coordinator = 1,
    /// The simulator.
    Simulator = 2,
    /// The controller.
    Controller = 3,
    /// The learner.
    Learner = 4,
    /// A simulated user or a person's client.
    Client = 5,
}

impl Role {
    /// The role of a code.
    ///
    /// # Errors
    /// [`MessageError::UnknownCode`].
    pub fn from_code(code: u32) -> Result<Self, MessageError> {
        Ok(match code {
            1 => Self::Coordinator,
            2 => Self::Simulator,
            3 => Self::Controller,
            4 => Self::Learner,
            5 => Self::Client,
            _ => {
                return Err(MessageError::UnknownCode {
                    field: "role",
                    code,
                });
            }
        })
    }
}

impl Hello {
    /// This process's greeting in `role` for `run_id`.
    pub fn new(role: Role, run_id: u64) -> Self {
        Self {
            protocol_version: PROTOCOL_VERSION,
            role: role as u32,
            run_id,
            pid: std::process::id(),
            reserved: 0,
        }
    }

    /// Checks the protocol, the run and the role.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, run_id: u64) -> Result<Role, MessageError> {
        if self.protocol_version != PROTOCOL_VERSION {
            return Err(MessageError::Protocol {
                got: self.protocol_version,
                expected: PROTOCOL_VERSION,
            });
        }
        if self.run_id != run_id {
            return Err(MessageError::OtherRun {
                got: self.run_id,
                expected: run_id,
            });
        }
        Role::from_code(self.role)
    }
}

/// The simulator's state after a control step (or at an episode's start, step 0).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::SimState")]
pub struct SimState {
    /// The run.
    pub run_id: u64,
    /// Episode index.
    pub episode: u32,
    /// Control steps taken in the episode.
    pub step: u32,
    /// Simulated time in the episode (s).
    pub time: f64,
    /// Entries of `observation` in use.
    pub observation_len: u32,
    /// Entries of the PDP arrays in use.
    pub pdp_len: u32,
    /// The observation.
    pub observation: [f64; MAX_OBSERVATION],
    /// The PDPs as measured from the state.
    pub measured_pdps: [f64; MAX_PDPS],
    /// The PDPs the plant ran the step with.
    pub applied_pdps: [f64; MAX_PDPS],
    /// The step's reward.
    pub reward: f64,
    /// Smallest drone–drone clearance (m; +∞ is sent as a large finite number).
    pub min_agent_distance: f64,
    /// Smallest drone–obstacle clearance (m).
    pub min_obstacle_distance: f64,
    /// Colliding pairs this step.
    pub collisions: u32,
    /// 1 when the episode has ended.
    pub done: u32,
}

impl SimState {
    /// A state of run `run_id` at `(episode, step, time)` with `observation` and the PDPs
    /// `(measured, applied)`; no reward, clearances of 1 m, no collision, not done.
    ///
    /// # Errors
    /// [`MessageError::Length`] for vectors past their capacity.
    pub fn new(
        run_id: u64,
        (episode, step, time): (u32, u32, f64),
        observation: &[f64],
        (measured, applied): (&[f64], &[f64]),
    ) -> Result<Self, MessageError> {
        Ok(Self {
            run_id,
            episode,
            step,
            time,
            observation_len: observation.len() as u32,
            pdp_len: applied.len() as u32,
            observation: fill::<MAX_OBSERVATION>("observation", observation)?,
            measured_pdps: fill::<MAX_PDPS>("measured_pdps", measured)?,
            applied_pdps: fill::<MAX_PDPS>("applied_pdps", applied)?,
            reward: 0.0,
            min_agent_distance: 1.0,
            min_obstacle_distance: 1.0,
            collisions: 0,
            done: 0,
        })
    }

    /// The observation in use.
    pub fn observation(&self) -> &[f64] {
        &self.observation[..(self.observation_len as usize).min(MAX_OBSERVATION)]
    }

    /// The measured PDPs in use.
    pub fn measured_pdps(&self) -> &[f64] {
        &self.measured_pdps[..(self.pdp_len as usize).min(MAX_PDPS)]
    }

    /// The applied PDPs in use.
    pub fn applied_pdps(&self) -> &[f64] {
        &self.applied_pdps[..(self.pdp_len as usize).min(MAX_PDPS)]
    }

    /// Checks the run, the widths against the domain, and that every number is finite.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        length(
            "observation_len",
            self.observation_len,
            expect.observation_dim,
        )?;
        length("pdp_len", self.pdp_len, expect.pdps.len())?;
        time("time", self.time, expect)?;
        finite("observation", self.observation())?;
        finite("measured_pdps", self.measured_pdps())?;
        finite("applied_pdps", self.applied_pdps())?;
        finite(
            "reward and clearances",
            &[
                self.reward,
                self.min_agent_distance,
                self.min_obstacle_distance,
            ],
        )?;
        if self.done > 1 {
            return Err(MessageError::UnknownCode {
                field: "done",
                code: self.done,
            });
        }
        Ok(())
    }
}

/// The controller's action for one control step.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Command")]
pub struct Command {
    /// The run.
    pub run_id: u64,
    /// Episode index.
    pub episode: u32,
    /// The step it answers: the simulator applies it to the state of that step.
    pub step: u32,
    /// Entries of `action` in use.
    pub action_len: u32,
    /// Entries of `pdps` in use.
    pub pdp_len: u32,
    /// The action (the drone swarm: the PDPs to apply; the DMC tasks: joint torques).
    pub action: [f64; MAX_ACTION],
    /// The PDPs this action applies (the drone swarm: the action itself; the DMC tasks: the
    /// commanded forward velocity), which the simulator reports back as applied.
    pub pdps: [f64; MAX_PDPS],
}

impl Command {
    /// The action in use.
    pub fn action(&self) -> &[f64] {
        &self.action[..(self.action_len as usize).min(MAX_ACTION)]
    }

    /// The applied PDPs in use.
    pub fn pdps(&self) -> &[f64] {
        &self.pdps[..(self.pdp_len as usize).min(MAX_PDPS)]
    }

    /// Checks the run, the widths and that every entry is finite.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        length("action_len", self.action_len, expect.action_dim)?;
        length("pdp_len", self.pdp_len, expect.pdps.len())?;
        finite("action", self.action())?;
        finite("pdps", self.pdps())
    }
}

/// The learner's predicted PDP trajectory: knots in time with a mean and a variance per PDP.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Reference")]
pub struct Reference {
    /// The run.
    pub run_id: u64,
    /// Rises by one with every new reference of the run.
    pub version: u64,
    /// Knots in use.
    pub knot_len: u32,
    /// PDPs per knot.
    pub pdp_len: u32,
    /// Knot times (s), increasing.
    pub times: [f64; MAX_KNOTS],
    /// Mean per knot and PDP.
    pub mean: [[f64; MAX_PDPS]; MAX_KNOTS],
    /// Variance per knot and PDP.
    pub var: [[f64; MAX_PDPS]; MAX_KNOTS],
}

impl Reference {
    /// The knot times in use.
    pub fn times(&self) -> &[f64] {
        &self.times[..(self.knot_len as usize).min(MAX_KNOTS)]
    }

    /// The mean of PDP `index` at time `t`, linearly between the knots ([`between_knots`]).
    pub fn mean_at(&self, t: f64, index: usize) -> f64 {
        let (a, b, w) = between_knots(self.times(), t);
        let (ma, mb) = (self.knot(a).0[index], self.knot(b).0[index]);
        ma + w * (mb - ma)
    }

    /// Mean and variance of knot `k`, PDPs in use.
    pub fn knot(&self, k: usize) -> (&[f64], &[f64]) {
        let d = (self.pdp_len as usize).min(MAX_PDPS);
        (&self.mean[k][..d], &self.var[k][..d])
    }

    /// Checks the run, the sizes, increasing times within the episode, finite means inside the
    /// PDPs' ranges and finite variances ≥ 0.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        length("pdp_len", self.pdp_len, expect.pdps.len())?;
        if self.knot_len == 0 || self.knot_len as usize > MAX_KNOTS {
            return Err(MessageError::Length {
                field: "knot_len",
                got: u64::from(self.knot_len),
                expected: MAX_KNOTS as u64,
            });
        }
        for (k, &t) in self.times().iter().enumerate() {
            time("times", t, expect)?;
            if k > 0 && t <= self.times[k - 1] {
                return Err(MessageError::OutOfRange {
                    field: format!("times[{k}] (after {})", self.times[k - 1]),
                    value: t,
                    low: self.times[k - 1],
                    high: expect.episode_duration,
                });
            }
            let (mean, var) = self.knot(k);
            finite("mean", mean)?;
            finite("var", var)?;
            for (i, (m, spec)) in mean.iter().zip(expect.pdps).enumerate() {
                if *m < spec.low || *m > spec.high {
                    return Err(MessageError::OutOfRange {
                        field: format!("mean[{k}][{i}] ({})", spec.name),
                        value: *m,
                        low: spec.low,
                        high: spec.high,
                    });
                }
            }
            if let Some(i) = var.iter().position(|v| *v < 0.0) {
                return Err(MessageError::OutOfRange {
                    field: format!("var[{k}][{i}]"),
                    value: var[i],
                    low: 0.0,
                    high: f64::INFINITY,
                });
            }
        }
        Ok(())
    }
}

/// What a feedback entry says about one PDP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Said {
    /// "More of this."
    Increase,
    /// "Like this."
    Keep,
    /// "Less of this."
    Decrease,
    /// A value.
    Value(f64),
}

/// Codes of [`Feedback::kind`].
const KIND_VALUE: u8 = 0;
const KIND_INCREASE: u8 = 1;
const KIND_KEEP: u8 = 2;
const KIND_DECREASE: u8 = 3;

/// A partial preference: at a time of an episode, something about some of the PDPs — or, with
/// `end_of_episode` set, a source's word that it has said all it will about that episode (the
/// learner's cue, in deterministic mode, that every earlier message of the source is in: one
/// publisher's messages arrive in order).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Feedback")]
pub struct Feedback {
    /// The run.
    pub run_id: u64,
    /// Who sent it (a simulated user's or a client's id).
    pub source: u64,
    /// Rises with every message of the source.
    pub sequence: u64,
    /// Episode time the feedback is about (s).
    pub time: f64,
    /// Bit `i` set: PDP `i` is named.
    pub mask: u32,
    /// The episode it is about.
    pub episode: u32,
    /// 1: the end-of-episode word (names no PDP); 0: feedback.
    pub end_of_episode: u32,
    /// Padding (zero).
    pub reserved: u32,
    /// Per PDP: 0 a value, 1 increase, 2 keep, 3 decrease.
    pub kind: [u8; MAX_PDPS],
    /// Per PDP: the value, where `kind` is 0.
    pub value: [f64; MAX_PDPS],
}

impl Feedback {
    /// A message naming the PDPs in `said` (index, what was said).
    ///
    /// # Errors
    /// [`MessageError::UnknownPdp`] for an index past [`MAX_PDPS`].
    pub fn new(
        run_id: u64,
        (source, sequence): (u64, u64),
        (episode, time): (u32, f64),
        said: &[(usize, Said)],
    ) -> Result<Self, MessageError> {
        let mut out = Self::end_of_episode(run_id, (source, sequence), episode);
        out.end_of_episode = 0;
        out.time = time;
        for &(index, what) in said {
            if index >= MAX_PDPS {
                return Err(MessageError::UnknownPdp {
                    index,
                    pdps: MAX_PDPS,
                });
            }
            out.mask |= 1 << index;
            (out.kind[index], out.value[index]) = match what {
                Said::Increase => (KIND_INCREASE, 0.0),
                Said::Keep => (KIND_KEEP, 0.0),
                Said::Decrease => (KIND_DECREASE, 0.0),
                Said::Value(v) => (KIND_VALUE, v),
            };
        }
        Ok(out)
    }

    /// Source `source`'s word that it has said all it will about `episode`.
    pub fn end_of_episode(run_id: u64, (source, sequence): (u64, u64), episode: u32) -> Self {
        Self {
            run_id,
            source,
            sequence,
            time: 0.0,
            mask: 0,
            episode,
            end_of_episode: 1,
            reserved: 0,
            kind: [0; MAX_PDPS],
            value: [0.0; MAX_PDPS],
        }
    }

    /// Whether this is the end-of-episode word.
    pub fn is_end_of_episode(&self) -> bool {
        self.end_of_episode == 1
    }

    /// What it says, PDP by PDP, after [`Self::validate`].
    ///
    /// # Errors
    /// [`MessageError::UnknownCode`] for a kind no variant has.
    pub fn said(&self) -> Result<Vec<(usize, Said)>, MessageError> {
        (0..MAX_PDPS)
            .filter(|i| self.mask & (1 << i) != 0)
            .map(|i| {
                Ok((
                    i,
                    match self.kind[i] {
                        KIND_VALUE => Said::Value(self.value[i]),
                        KIND_INCREASE => Said::Increase,
                        KIND_KEEP => Said::Keep,
                        KIND_DECREASE => Said::Decrease,
                        code => {
                            return Err(MessageError::UnknownCode {
                                field: "kind",
                                code: u32::from(code),
                            });
                        }
                    },
                ))
            })
            .collect()
    }

    /// Checks the run, the time, that it names some PDP and only the domain's, that every kind
    /// is known and every value finite and inside its PDP's range.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        match self.end_of_episode {
            0 => {}
            1 if self.mask == 0 => return Ok(()),
            1 => {
                return Err(MessageError::Length {
                    field: "named PDPs of an end-of-episode word",
                    got: u64::from(self.mask.count_ones()),
                    expected: 0,
                });
            }
            code => {
                return Err(MessageError::UnknownCode {
                    field: "end_of_episode",
                    code,
                });
            }
        }
        time("time", self.time, expect)?;
        let pdps = expect.pdps.len();
        if self.mask == 0 {
            return Err(MessageError::Length {
                field: "named PDPs",
                got: 0,
                expected: pdps as u64,
            });
        }
        if let Some(index) = (pdps..32).find(|i| self.mask & (1 << i) != 0) {
            return Err(MessageError::UnknownPdp { index, pdps });
        }
        for (i, said) in self.said()? {
            if let Said::Value(v) = said {
                finite("value", &[v]).map_err(|_| MessageError::NotFinite {
                    field: "value",
                    index: i,
                    value: v,
                })?;
                let spec = &expect.pdps[i];
                if v < spec.low || v > spec.high {
                    return Err(MessageError::OutOfRange {
                        field: format!("value[{i}] ({})", spec.name),
                        value: v,
                        low: spec.low,
                        high: spec.high,
                    });
                }
            }
        }
        Ok(())
    }
}

/// What a [`Control`] message asks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ControlKind {
    /// Start episode `episode` from `seed`.
    Start = 1,
    /// Reset the current episode.
    Reset = 2,
    /// Stop the run: every node ends.
    Stop = 3,
    /// Hold the simulator.
    Pause = 4,
    /// Let it go on.
    Resume = 5,
}

/// A run-level instruction.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Control")]
pub struct Control {
    /// The run.
    pub run_id: u64,
    /// Rises with every control message of the run.
    pub sequence: u64,
    /// The episode it concerns.
    pub episode: u32,
    /// A [`ControlKind`] code.
    pub kind: u32,
    /// The episode's seed (for `Start`).
    pub seed: u64,
}

impl Control {
    /// A control message.
    pub fn new(run_id: u64, sequence: u64, kind: ControlKind, episode: u32, seed: u64) -> Self {
        Self {
            run_id,
            sequence,
            episode,
            kind: kind as u32,
            seed,
        }
    }

    /// Checks the run and the kind.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, run_id: u64) -> Result<ControlKind, MessageError> {
        if self.run_id != run_id {
            return Err(MessageError::OtherRun {
                got: self.run_id,
                expected: run_id,
            });
        }
        Ok(match self.kind {
            1 => ControlKind::Start,
            2 => ControlKind::Reset,
            3 => ControlKind::Stop,
            4 => ControlKind::Pause,
            5 => ControlKind::Resume,
            code => {
                return Err(MessageError::UnknownCode {
                    field: "kind",
                    code,
                });
            }
        })
    }
}

/// What became of a feedback message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum AckStatus {
    /// Logged and fitted: it counts.
    Accepted = 1,
    /// Refused: malformed, of another run, out of sequence, or naming what the domain lacks.
    Refused = 2,
    /// Refused: over the learner's rate limit (its source, or every source together, sent more
    /// than its settings allow per second of episode time).
    RateLimited = 3,
    /// A message the learner had already handled (a sender repeating what a restarted learner
    /// may have missed): nothing more is done with it.
    Duplicate = 4,
    /// A source's end-of-episode word, received.
    EpisodeEnd = 5,
}

/// The learner's answer to one feedback message of a source.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Ack")]
pub struct Ack {
    /// The run.
    pub run_id: u64,
    /// The feedback's source.
    pub source: u64,
    /// The feedback's sequence number.
    pub sequence: u64,
    /// An [`AckStatus`] code.
    pub status: u32,
    /// The episode the feedback said it was about.
    pub episode: u32,
    /// Items the learner holds now.
    pub items: u64,
    /// The version of the first reference that takes the item in (published as soon as it is
    /// fitted in interactive mode, once the episode's feedback is in otherwise).
    pub reference_version: u64,
    /// The learner's count of answers sent over the run, this one included (from 1): a
    /// subscriber that sees it jump by more than one knows how many answers its queue lost.
    pub serial: u64,
}

impl Ack {
    /// The status.
    ///
    /// # Errors
    /// [`MessageError::UnknownCode`].
    pub fn status(&self) -> Result<AckStatus, MessageError> {
        Ok(match self.status {
            1 => AckStatus::Accepted,
            2 => AckStatus::Refused,
            3 => AckStatus::RateLimited,
            4 => AckStatus::Duplicate,
            5 => AckStatus::EpisodeEnd,
            code => {
                return Err(MessageError::UnknownCode {
                    field: "status",
                    code,
                });
            }
        })
    }
}

/// The learner's word that it has taken in every feedback message about an episode that had
/// arrived by the time it saw the episode's last state: the coordinator closes an episode only
/// once it has one. Sent again when a later message changes the episode's count (the latest
/// for late joiners); the learner's persisted tally, not this, is what a run's results count.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Tally")]
pub struct Tally {
    /// The run.
    pub run_id: u64,
    /// Feedback items taken in about the episode, over every source.
    pub accepted: u64,
    /// Items the learner holds now (over the run).
    pub items: u64,
    /// The episode.
    pub episode: u32,
    /// Padding (zero).
    pub reserved: u32,
}

impl Tally {
    /// Checks the run.
    ///
    /// # Errors
    /// [`MessageError::OtherRun`].
    pub fn validate(&self, run_id: u64) -> Result<(), MessageError> {
        if self.run_id != run_id {
            return Err(MessageError::OtherRun {
                got: self.run_id,
                expected: run_id,
            });
        }
        Ok(())
    }
}

/// What a client asks of the coordinator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum RequestKind {
    /// Hold the simulator.
    Pause = 1,
    /// Let it go on.
    Resume = 2,
}

/// A client's request to the coordinator, which passes it on as a [`Control`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Request")]
pub struct Request {
    /// The run.
    pub run_id: u64,
    /// The client.
    pub source: u64,
    /// A [`RequestKind`] code.
    pub kind: u32,
    /// Padding (zero).
    pub reserved: u32,
}

impl Request {
    /// A request.
    pub fn new(run_id: u64, source: u64, kind: RequestKind) -> Self {
        Self {
            run_id,
            source,
            kind: kind as u32,
            reserved: 0,
        }
    }

    /// Checks the run and the kind.
    ///
    /// # Errors
    /// [`MessageError::OtherRun`], [`MessageError::UnknownCode`].
    pub fn validate(&self, run_id: u64) -> Result<RequestKind, MessageError> {
        if self.run_id != run_id {
            return Err(MessageError::OtherRun {
                got: self.run_id,
                expected: run_id,
            });
        }
        Ok(match self.kind {
            1 => RequestKind::Pause,
            2 => RequestKind::Resume,
            code => {
                return Err(MessageError::UnknownCode {
                    field: "kind",
                    code,
                });
            }
        })
    }
}

/// Sequence numbers per source: each message must come after the last accepted one of its
/// source; a jump forward (messages lost on the way) is accepted and counted.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sequences {
    next: std::collections::BTreeMap<u64, u64>,
    /// Messages that came after a gap.
    pub gaps: u64,
}

impl Sequences {
    /// Per source, the smallest sequence number still acceptable.
    pub fn next(&self) -> &std::collections::BTreeMap<u64, u64> {
        &self.next
    }

    /// Sequences that accept, per source, from `next` on (a restarted receiver's).
    pub fn resume(next: std::collections::BTreeMap<u64, u64>) -> Self {
        Self { next, gaps: 0 }
    }

    /// Accepts `sequence` from `source`, or refuses a repeat or an earlier one.
    ///
    /// # Errors
    /// [`MessageError::Sequence`].
    pub fn accept(&mut self, source: u64, sequence: u64) -> Result<(), MessageError> {
        let next = self.next.entry(source).or_insert(0);
        if sequence < *next {
            return Err(MessageError::Sequence {
                source_id: source,
                got: sequence,
                expected: *next,
            });
        }
        if sequence > *next {
            self.gaps += 1;
        }
        *next = sequence + 1;
        Ok(())
    }
}
