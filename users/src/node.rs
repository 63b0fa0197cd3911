//! The simulated user on the pipeline: it watches the simulator's states and sends its
//! teacher's answers as [`Feedback`].

use auc_ipc::link::{
    ACK, CONTROL, FEEDBACK, HELLO, Inbox, Link, LinkError, Outbox, SIM_STATE, Service, Wakeup,
};
use auc_ipc::message::{Ack, Control, Feedback, Hello, Role, RunDomain, SimState};
use auc_ipc::node::{NodeError, PipelineNode, Progress, stop_requested};

use crate::teacher::{PartialTeacher, TeacherCounts};

/// The time constant of a person's view of a measured PDP (s).
pub const PERCEPTION: f64 = 0.5;

/// What a person makes of a measured PDP: its recent course, not one instant (a walker's
/// speed swings with every stride) — an exponential average over [`PERCEPTION`] seconds.
/// Start a new one for each episode.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Perception {
    last: Option<(f64, Vec<f64>)>,
}

impl Perception {
    /// The perceived PDPs once `measured` is seen at `time`.
    pub fn see(&mut self, time: f64, measured: &[f64]) -> Vec<f64> {
        let perceived = match self.last.take() {
            Some((t, mut seen)) if seen.len() == measured.len() && time > t => {
                let w = (time - t) / (PERCEPTION + (time - t));
                for (s, m) in seen.iter_mut().zip(measured) {
                    *s += w * (m - *s);
                }
                seen
            }
            _ => measured.to_vec(),
        };
        self.last = Some((time, perceived.clone()));
        perceived
    }
}

/// Which PDPs of a state the user judges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Watches {
    /// The PDPs the plant ran with (the drone swarm's thresholds and cluster size).
    Applied,
    /// The PDPs measured from the state (the DMC tasks' forward velocity).
    Measured,
}

/// The simulated user's node.
pub struct UserNode<S: Service> {
    teacher: PartialTeacher,
    watches: Watches,
    run_id: u64,
    source: u64,
    domain: RunDomain,
    states: Inbox<S, SimState>,
    control: Inbox<S, Control>,
    feedback: Outbox<S, Feedback>,
    acks: Inbox<S, Ack>,
    hellos: Inbox<S, Hello>,
    /// What it sent that the learner has not acknowledged yet, in order: sent again when a
    /// (restarted) learner greets the run.
    unacknowledged: Vec<Feedback>,
    wakeups: Vec<Wakeup<S>>,
    episode: Option<u32>,
    /// The measured PDPs as perceived so far this episode.
    perceived: Perception,
    /// The last step of the episode it has watched.
    last_step: Option<u32>,
    sequence: u64,
    refused: u64,
}

impl<S: Service> std::fmt::Debug for UserNode<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UserNode")
            .field("run_id", &self.run_id)
            .field("source", &self.source)
            .field("sent", &self.sequence)
            .finish_non_exhaustive()
    }
}

fn link_error(e: LinkError) -> NodeError {
    NodeError::new("user", e)
}

impl<S: Service> UserNode<S> {
    /// The user `teacher` of run `run_id`, sending as `source`, judging `watches`.
    ///
    /// # Errors
    /// A topic that cannot be opened.
    pub fn new(
        teacher: PartialTeacher,
        watches: Watches,
        (run_id, source): (u64, u64),
        domain: RunDomain,
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        Ok(Self {
            states: link.inbox(&SIM_STATE).map_err(link_error)?,
            control: link.inbox(&CONTROL).map_err(link_error)?,
            feedback: link.outbox(&FEEDBACK).map_err(link_error)?,
            acks: link.inbox(&ACK).map_err(link_error)?,
            hellos: link.inbox(&HELLO).map_err(link_error)?,
            unacknowledged: Vec::new(),
            wakeups: vec![
                link.wakeup(&SIM_STATE).map_err(link_error)?,
                link.wakeup(&CONTROL).map_err(link_error)?,
            ],
            teacher,
            watches,
            run_id,
            source,
            domain,
            episode: None,
            perceived: Perception::default(),
            last_step: None,
            sequence: 0,
            refused: 0,
        })
    }

    /// Takes the topics' wake-ups out, for [`auc_ipc::node::run_process`] to sleep on while it
    /// steps the node.
    pub fn take_wakeups(&mut self) -> Vec<Wakeup<S>> {
        std::mem::take(&mut self.wakeups)
    }

    /// Messages sent so far (feedback and end-of-episode words).
    pub fn sent(&self) -> u64 {
        self.sequence
    }

    /// States refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// The teacher's counts.
    pub fn counts(&self) -> TeacherCounts {
        self.teacher.counts()
    }

    fn send(&mut self, feedback: Feedback) -> Result<(), NodeError> {
        self.feedback.send(feedback).map_err(link_error)?;
        self.unacknowledged.push(feedback);
        self.sequence += 1;
        Ok(())
    }

    /// Takes in the learner's acknowledgements and, when a learner greets the run (restarted
    /// after its process died), sends again what it has not acknowledged.
    fn follow_learner(&mut self) -> Result<bool, NodeError> {
        let mut worked = false;
        while let Some(ack) = self.acks.receive().map_err(link_error)? {
            worked = true;
            if ack.source == self.source && ack.run_id == self.run_id {
                self.unacknowledged.retain(|f| f.sequence != ack.sequence);
            }
        }
        let mut greeted = false;
        while let Some(hello) = self.hellos.receive().map_err(link_error)? {
            worked = true;
            greeted |= hello.validate(self.run_id) == Ok(Role::Learner);
        }
        if greeted {
            for f in self.unacknowledged.clone() {
                self.feedback.send(f).map_err(link_error)?;
            }
        }
        Ok(worked)
    }

    fn watch(&mut self, state: &SimState) -> Result<(), NodeError> {
        if state.validate(&self.domain.expect(self.run_id)).is_err() {
            self.refused += 1;
            return Ok(());
        }
        if self.episode != Some(state.episode) {
            self.episode = Some(state.episode);
            self.teacher.start_episode();
            self.perceived = Perception::default();
            self.last_step = None;
        }
        // A state seen already (a restarted simulator publishes where it stood again).
        if self.last_step.is_some_and(|s| state.step <= s) {
            return Ok(());
        }
        self.last_step = Some(state.step);
        if state.done == 1 {
            let end =
                Feedback::end_of_episode(self.run_id, (self.source, self.sequence), state.episode);
            self.send(end)?;
            return Ok(());
        }
        let shown = match self.watches {
            Watches::Applied => state.applied_pdps().to_vec(),
            Watches::Measured => self.perceived.see(state.time, state.measured_pdps()),
        };
        if let Some(said) = self.teacher.observe(state.time, &shown) {
            let feedback = Feedback::new(
                self.run_id,
                (self.source, self.sequence),
                (state.episode, state.time),
                &said,
            )
            .map_err(|e| NodeError::new("user", e))?;
            self.send(feedback)?;
        }
        Ok(())
    }
}

impl<S: Service> PipelineNode for UserNode<S> {
    fn name(&self) -> &str {
        "user"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let mut worked = false;
        let (controlled, stop) = stop_requested(&self.control, self.run_id).map_err(link_error)?;
        if stop {
            return Ok(Progress::Finished);
        }
        worked |= controlled;
        worked |= self.follow_learner()?;
        while let Some(state) = self.states.receive().map_err(link_error)? {
            worked = true;
            self.watch(&state)?;
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}
