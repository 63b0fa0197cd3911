//! Driving the pipeline's nodes. A node's work is [`PipelineNode::step`]: handle what has
//! arrived and say whether it did something, is waiting for input, or is finished. The same
//! node code runs two ways:
//!
//! * [`run_process`]: one node in its process, asleep in a WaitSet on its topics' wake-ups
//!   (and a periodic tick) whenever it is waiting — no busy loop;
//! * [`run_round_robin`]: every node in one thread over iceoryx2's `local::Service`, each
//!   stepped in turn — deterministic, and easy to follow in a debugger. When a whole round
//!   finds every node waiting, nothing can ever arrive, and the run is stuck: that is an error,
//!   not a hang.

use std::time::Duration;

use iceoryx2::prelude::{CallbackProgression, WaitSetBuilder, ipc};
use iceoryx2::signal_handling_mode::SignalHandlingMode;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::signal::{NonFatalFetchableSignal, SignalHandler};

use crate::link::{LinkError, Wakeup};

/// What a node's step did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// It handled something; step again.
    Worked,
    /// Nothing to do until a message arrives.
    Waiting,
    /// The node is done (the run stopped).
    Finished,
}

/// Why a node stopped with an error: which node, and what went wrong.
#[derive(Debug, thiserror::Error)]
#[error("{node}: {message}")]
pub struct NodeError {
    /// The node.
    pub node: String,
    /// What went wrong.
    pub message: String,
    /// Whether the process was asked to stop (SIGINT, SIGTERM) rather than failed.
    pub interrupted: bool,
}

impl NodeError {
    /// An error of node `node`.
    pub fn new(node: &str, message: impl std::fmt::Display) -> Self {
        Self {
            node: node.into(),
            message: message.to_string(),
            interrupted: false,
        }
    }

    /// Node `node`'s error for a failure, as a function: `.map_err(NodeError::of("sim"))`.
    pub fn of<E: std::fmt::Display>(node: &'static str) -> impl Fn(E) -> Self {
        move |e| Self::new(node, e)
    }

    /// Node `node`'s process was asked to stop by `signal`.
    pub fn interrupted(node: &str, signal: &str) -> Self {
        Self {
            interrupted: true,
            ..Self::new(node, format!("stopped by {signal}"))
        }
    }
}

/// A node of the pipeline.
pub trait PipelineNode {
    /// Its name (`sim`, `controller`, `learner`, `user`, ...).
    fn name(&self) -> &str;

    /// Handles what has arrived.
    ///
    /// # Errors
    /// Whatever stops the node (a refused message is counted, not an error).
    fn step(&mut self) -> Result<Progress, NodeError>;

    /// Messages it refused so far (the run's report sums them by node name:
    /// [`crate::ports::Refused`]).
    fn refused(&self) -> u64 {
        0
    }
}

/// Takes every control message that has arrived: `(whether any did, whether one of them stops
/// run `run_id`)` — the check each node makes first in its step.
///
/// # Errors
/// A receive failure.
pub fn stop_requested<S: iceoryx2::service::Service>(
    control: &crate::link::Inbox<S, crate::message::Control>,
    run_id: u64,
) -> Result<(bool, bool), LinkError> {
    let mut any = false;
    while let Some(c) = control.receive()? {
        any = true;
        if c.validate(run_id) == Ok(crate::message::ControlKind::Stop) {
            return Ok((true, true));
        }
    }
    Ok((any, false))
}

/// The stop signal (SIGINT, SIGTERM) that has arrived since the last look, if one has.
///
/// iceoryx2's handler catches a dozen signals (SIGCONT, SIGURG, SIGPROF, … as well) and keeps
/// the last one; any of them cuts a WaitSet's wait short, which the WaitSet calls an
/// "interrupt", and its own termination check takes the signal without saying which of the two
/// it was. So the WaitSet leaves signals alone and a node looks itself, before each wait and
/// after one cut short: it stops for these two and sleeps on through the others. (A signal that
/// lands between the look and the wait is seen at the next tick.)
pub fn stop_signal() -> Option<&'static str> {
    match SignalHandler::last_signal() {
        Some(NonFatalFetchableSignal::Interrupt) => Some("SIGINT"),
        Some(NonFatalFetchableSignal::Terminate) => Some("SIGTERM"),
        _ => None,
    }
}

/// Runs `node` until it finishes, asleep on `wakeups` (and waking at least every `tick` to look
/// again) whenever it is waiting. Process mode is `ipc::Service`'s: its wake-ups are file
/// descriptors a WaitSet can sleep on.
///
/// # Errors
/// The node's error, or a WaitSet failure.
pub fn run_process(
    node: &mut dyn PipelineNode,
    wakeups: &[Wakeup<ipc::Service>],
    tick: Duration,
) -> Result<(), NodeError> {
    let name = node.name().to_string();
    let fail =
        |what: &str, e: &dyn std::fmt::Debug| NodeError::new(&name, format!("{what}: {e:?}"));
    // Signals are looked at here (`stop_signal`), not by the WaitSet; the first look installs
    // iceoryx2's handler, before the first wait.
    if let Some(signal) = stop_signal() {
        return Err(NodeError::interrupted(&name, signal));
    }
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| fail("creating its WaitSet", &e))?;
    let mut guards = Vec::with_capacity(wakeups.len());
    for wakeup in wakeups {
        guards.push(
            waitset
                .attach_notification(wakeup.listener())
                .map_err(|e| fail("attaching a wake-up", &e))?,
        );
    }
    let _tick = waitset
        .attach_interval(tick)
        .map_err(|e| fail("attaching its tick", &e))?;
    loop {
        match node.step()? {
            Progress::Worked => {}
            Progress::Finished => return Ok(()),
            Progress::Waiting => {
                // On SIGINT or SIGTERM the node stops (its caller cleans up) instead of
                // waiting on.
                if let Some(signal) = stop_signal() {
                    return Err(NodeError::interrupted(&name, signal));
                }
                match waitset
                    .wait_and_process_once(|_| CallbackProgression::Stop)
                    .map_err(|e| fail("waiting", &e))?
                {
                    // Some signal cut the wait short: which?
                    WaitSetRunResult::Interrupt => {
                        if let Some(signal) = stop_signal() {
                            return Err(NodeError::interrupted(&name, signal));
                        }
                    }
                    WaitSetRunResult::TerminationRequest
                    | WaitSetRunResult::StopRequest
                    | WaitSetRunResult::AllEventsHandled => {}
                }
                for wakeup in wakeups {
                    wakeup
                        .clear()
                        .map_err(|e: LinkError| NodeError::new(&name, e))?;
                }
            }
        }
    }
}

/// Steps every node in turn until all are finished.
///
/// # Errors
/// A node's error, or [`NodeError`] naming the waiting nodes when a whole round finds every
/// unfinished node waiting (nothing can arrive any more: the run is stuck).
pub fn run_round_robin(nodes: &mut [&mut dyn PipelineNode]) -> Result<(), NodeError> {
    let mut finished = vec![false; nodes.len()];
    loop {
        let mut worked = false;
        for (node, done) in nodes.iter_mut().zip(&mut finished) {
            if *done {
                continue;
            }
            match node.step()? {
                Progress::Worked => worked = true,
                Progress::Waiting => {}
                Progress::Finished => {
                    *done = true;
                    worked = true;
                }
            }
        }
        if finished.iter().all(|d| *d) {
            return Ok(());
        }
        if !worked {
            let waiting: Vec<&str> = nodes
                .iter()
                .zip(&finished)
                .filter(|(_, d)| !**d)
                .map(|(n, _)| n.name())
                .collect();
            return Err(NodeError::new(
                "pipeline",
                format!(
                    "stuck: {} all wait and nothing can arrive",
                    waiting.join(", ")
                ),
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Counter {
        name: &'static str,
        left: u32,
        waits: bool,
    }

    impl PipelineNode for Counter {
        fn name(&self) -> &str {
            self.name
        }

        fn step(&mut self) -> Result<Progress, NodeError> {
            if self.left == 0 {
                return Ok(if self.waits {
                    Progress::Waiting
                } else {
                    Progress::Finished
                });
            }
            self.left -= 1;
            Ok(Progress::Worked)
        }
    }

    #[test]
    fn round_robin_runs_until_every_node_is_finished() {
        let mut a = Counter {
            name: "a",
            left: 3,
            waits: false,
        };
        let mut b = Counter {
            name: "b",
            left: 7,
            waits: false,
        };
        run_round_robin(&mut [&mut a, &mut b]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((a.left, b.left), (0, 0));
    }

    #[test]
    fn a_round_in_which_every_node_waits_is_a_stuck_run_not_a_hang() {
        let mut a = Counter {
            name: "sim",
            left: 2,
            waits: true,
        };
        let mut b = Counter {
            name: "controller",
            left: 0,
            waits: true,
        };
        let error = run_round_robin(&mut [&mut a, &mut b])
            .err()
            .map(|e| e.to_string());
        assert_eq!(
            error.as_deref(),
            Some("pipeline: stuck: sim, controller all wait and nothing can arrive")
        );
    }
}
