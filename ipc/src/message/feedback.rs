//! A user's feedback and the learner's answers: acknowledgements, tallies, each source's sequence.

use super::*;

/// Which way a user wants one PDP to go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// "More of this."
    Increase,
    /// "Like this."
    Keep,
    /// "Less of this."
    Decrease,
}

/// A user's preference on one PDP: a direction relative to the run's value at the moment said,
/// or a value — on the wire (a [`Feedback`] entry), in the learner's log and in its model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum Preference {
    /// An explicit target value.
    Value(f64),
    /// A direction relative to the run's value at the item's time.
    Direction(Direction),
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
        said: &[(usize, Preference)],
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
                Preference::Direction(Direction::Increase) => (KIND_INCREASE, 0.0),
                Preference::Direction(Direction::Keep) => (KIND_KEEP, 0.0),
                Preference::Direction(Direction::Decrease) => (KIND_DECREASE, 0.0),
                Preference::Value(v) => (KIND_VALUE, v),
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
    pub fn preferences(&self) -> Result<Vec<(usize, Preference)>, MessageError> {
        (0..MAX_PDPS)
            .filter(|i| self.mask & (1 << i) != 0)
            .map(|i| {
                Ok((
                    i,
                    match self.kind[i] {
                        KIND_VALUE => Preference::Value(self.value[i]),
                        KIND_INCREASE => Preference::Direction(Direction::Increase),
                        KIND_KEEP => Preference::Direction(Direction::Keep),
                        KIND_DECREASE => Preference::Direction(Direction::Decrease),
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
        for (i, said) in self.preferences()? {
            if let Preference::Value(v) = said {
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
