//! Greetings, the coordinator's control of episodes, and the clients' requests.

use super::*;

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
