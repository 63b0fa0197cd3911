//! The learner on the pipeline: partial feedback in, through the durable log and the GPLVM, the
//! predicted PDP trajectory out as a [`Reference`].
//!
//! Every message is checked first; a bad one is counted and never acted on. In deterministic
//! mode a new reference goes out when a source says it has finished an episode (its
//! end-of-episode word, which arrives after all its feedback about it), so a run is the same
//! however the processes are scheduled; in interactive mode, after every item the model takes
//! in. Before any feedback the reference is every PDP at its default.

use auc_ipc::link::{
    ACK, CONTROL, FEEDBACK, Inbox, Link, LinkError, Outbox, REFERENCE, SIM_STATE, Service, Wakeup,
};
use auc_ipc::message::{
    Ack, AckStatus, Control, Expect, Feedback, MAX_KNOTS, MAX_PDPS, Reference, RunDomain, Said,
    Sequences, SimState, between_knots, fill,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress, stop_requested};

use crate::SafetyTerm;
use crate::feedback::{Direction, FeedbackItem, Preference};
use crate::learner::Learner;

/// Turns an episode's `(time, observation)` states into the learner's safety term (the safety
/// model's `p_safe` there); an error says why it cannot.
pub type SafetyHook = Box<dyn FnMut(&[(f64, Vec<f64>)]) -> Result<SafetyTerm, String>>;

/// What the node keeps across a restart of its process (the model is rebuilt from the log).
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct NodeState {
    version: u64,
    published: Option<(Vec<f64>, Vec<Vec<f64>>)>,
    sequences: std::collections::BTreeMap<u64, u64>,
    last_item: std::collections::BTreeMap<u64, (u32, f64)>,
}

/// The safety term's source and the episode's states it is anchored at.
struct Safety {
    hook: SafetyHook,
    every: f64,
    states: Vec<(f64, Vec<f64>)>,
}

/// What the learner node has refused and taken in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LearnerCounts {
    /// Feedback items learned from.
    pub accepted: u64,
    /// Feedback messages refused (failed checks, repeats, items the learner refused).
    pub refused_feedback: u64,
    /// States refused.
    pub refused_states: u64,
    /// References published.
    pub references: u64,
    /// Of the refused feedback, items that came too soon after their source's last (at most
    /// one per [`Ack::SPACING`] s of episode time): a flood is refused, not fitted.
    pub rate_limited: u64,
}

/// The learner node.
pub struct LearnerNode<S: Service> {
    learner: Learner,
    run_id: u64,
    domain: RunDomain,
    interactive: bool,
    knots: usize,
    feedback: Inbox<S, Feedback>,
    states: Inbox<S, SimState>,
    control: Inbox<S, Control>,
    references: Outbox<S, Reference>,
    acks: Outbox<S, Ack>,
    /// Per source, the episode and time of its last item taken in.
    last_item: std::collections::BTreeMap<u64, (u32, f64)>,
    wakeups: Vec<Wakeup<S>>,
    sequences: Sequences,
    /// The last reference published: knot times and means.
    published: Option<(Vec<f64>, Vec<Vec<f64>>)>,
    safety: Option<Safety>,
    state_file: Option<std::path::PathBuf>,
    version: u64,
    counts: LearnerCounts,
}

impl<S: Service> std::fmt::Debug for LearnerNode<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnerNode")
            .field("run_id", &self.run_id)
            .field("version", &self.version)
            .field("counts", &self.counts)
            .finish_non_exhaustive()
    }
}

fn link_error(e: LinkError) -> NodeError {
    NodeError::new("learner", e)
}

impl<S: Service> LearnerNode<S> {
    /// The node for `learner` (its log already read back) in run `run_id`, publishing
    /// references of `knots` knots (at most [`MAX_KNOTS`]); publishes the current reference at
    /// once.
    ///
    /// # Errors
    /// A topic that cannot be opened, or a first reference that cannot be predicted.
    pub fn new(
        learner: Learner,
        run_id: u64,
        domain: RunDomain,
        (knots, interactive): (usize, bool),
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        Self::resumable(learner, run_id, domain, (knots, interactive), None, link)
    }

    /// [`Self::new`], keeping the node's own state (the reference last published, each source's
    /// next sequence number, the rate limit's clock) in `state_file` after every message. A node
    /// started where that file exists — a restart after its process died — takes it up instead of
    /// publishing a first reference: with the model rebuilt from the log, it is the node that
    /// died, less nothing it acknowledged.
    ///
    /// # Errors
    /// As [`Self::new`], or a state file that cannot be read.
    pub fn resumable(
        learner: Learner,
        run_id: u64,
        domain: RunDomain,
        (knots, interactive): (usize, bool),
        state_file: Option<std::path::PathBuf>,
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        let mut node = Self {
            feedback: link.inbox(&FEEDBACK).map_err(link_error)?,
            states: link.inbox(&SIM_STATE).map_err(link_error)?,
            control: link.inbox(&CONTROL).map_err(link_error)?,
            references: link.outbox(&REFERENCE).map_err(link_error)?,
            acks: link.outbox(&ACK).map_err(link_error)?,
            last_item: std::collections::BTreeMap::new(),
            wakeups: vec![
                link.wakeup(&FEEDBACK).map_err(link_error)?,
                link.wakeup(&SIM_STATE).map_err(link_error)?,
                link.wakeup(&CONTROL).map_err(link_error)?,
            ],
            learner,
            run_id,
            domain,
            interactive,
            knots: knots.clamp(2, MAX_KNOTS),
            sequences: Sequences::default(),
            published: None,
            safety: None,
            version: 0,
            counts: LearnerCounts::default(),
            state_file,
        };
        match node.restore()? {
            true => {}
            false => node.publish()?,
        }
        Ok(node)
    }

    /// Takes the topics' wake-ups out, for [`auc_ipc::node::run_process`] to sleep on while it
    /// steps the node.
    pub fn take_wakeups(&mut self) -> Vec<Wakeup<S>> {
        std::mem::take(&mut self.wakeups)
    }

    /// What the node has refused and taken in.
    pub fn counts(&self) -> LearnerCounts {
        self.counts
    }

    /// The learner (log and model).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The reference's knot times.
    pub fn knot_times(&self) -> Vec<f64> {
        let d = self.domain.duration;
        (0..self.knots)
            .map(|k| d * k as f64 / (self.knots - 1) as f64)
            .collect()
    }

    fn expect(&self) -> Expect<'_> {
        self.domain.expect(self.run_id)
    }

    /// Predicts at the knots and publishes the result as the next version.
    fn publish(&mut self) -> Result<(), NodeError> {
        let times = self.knot_times();
        let prediction = self
            .learner
            .predict(&times)
            .map_err(|e| NodeError::new("learner", format!("predicting the reference: {e}")))?;
        let mut mean = [[0.0; MAX_PDPS]; MAX_KNOTS];
        let mut var = [[0.0; MAX_PDPS]; MAX_KNOTS];
        for (k, (m, v)) in prediction.mean.iter().zip(&prediction.var).enumerate() {
            for (i, spec) in self.domain.specs.iter().enumerate() {
                // The GP's mean may stray a little past a bound; the reference may not.
                mean[k][i] = m[i].clamp(spec.low, spec.high);
                var[k][i] = v[i].max(0.0);
            }
        }
        self.version += 1;
        let reference = Reference {
            run_id: self.run_id,
            version: self.version,
            knot_len: times.len() as u32,
            pdp_len: self.domain.specs.len() as u32,
            times: fill::<MAX_KNOTS>("times", &times).map_err(|e| NodeError::new("learner", e))?,
            mean,
            var,
        };
        reference
            .validate(&self.expect())
            .map_err(|e| NodeError::new("learner", format!("its own reference: {e}")))?;
        self.references.send(reference).map_err(link_error)?;
        self.published = Some((
            times,
            prediction
                .mean
                .iter()
                .map(|m| {
                    m.iter()
                        .zip(&self.domain.specs)
                        .map(|(v, spec)| v.clamp(spec.low, spec.high))
                        .collect()
                })
                .collect(),
        ));
        self.counts.references += 1;
        Ok(())
    }

    /// Takes up the state a previous process of this node left; whether there was one.
    fn restore(&mut self) -> Result<bool, NodeError> {
        let Some(path) = &self.state_file else {
            return Ok(false);
        };
        if !path.exists() {
            return Ok(false);
        }
        let text = std::fs::read_to_string(path)
            .map_err(|e| NodeError::new("learner", format!("reading {}: {e}", path.display())))?;
        let state: NodeState = serde_json::from_str(&text)
            .map_err(|e| NodeError::new("learner", format!("{}: {e}", path.display())))?;
        self.version = state.version;
        self.published = state.published;
        // The log is ahead of the state file when the process died between taking an item in
        // and writing the file (during the fit): the log's word is final.
        let mut next = state.sequences;
        for record in self.learner.log().records() {
            if let Some((source, sequence)) = record.from {
                let n = next.entry(source).or_insert(0);
                *n = (*n).max(sequence + 1);
            }
        }
        self.sequences = Sequences::resume(next);
        self.last_item = state.last_item;
        Ok(true)
    }

    /// Writes the node's state (atomically: a temporary file renamed into place).
    fn persist(&self) -> Result<(), NodeError> {
        let Some(path) = &self.state_file else {
            return Ok(());
        };
        let state = NodeState {
            version: self.version,
            published: self.published.clone(),
            sequences: self.sequences.next().clone(),
            last_item: self.last_item.clone(),
        };
        let fail = |e: &dyn std::fmt::Display| {
            NodeError::new("learner", format!("writing {}: {e}", path.display()))
        };
        if let Some(folder) = path.parent() {
            std::fs::create_dir_all(folder).map_err(|e| fail(&e))?;
        }
        let tmp = path.with_extension("tmp");
        let text = serde_json::to_string(&state).map_err(|e| fail(&e))?;
        std::fs::write(&tmp, text).map_err(|e| fail(&e))?;
        std::fs::rename(&tmp, path).map_err(|e| fail(&e))
    }

    /// At the end of every episode from now on, `hook` turns the episode's states (one every
    /// `every` seconds) into the safety term the model is updated with before the next
    /// reference goes out.
    pub fn with_safety(mut self, hook: SafetyHook, every: f64) -> Self {
        self.safety = Some(Safety {
            hook,
            every,
            states: Vec::new(),
        });
        self
    }

    fn watch(&mut self, state: &SimState) {
        if state.validate(&self.expect()).is_err() {
            self.counts.refused_states += 1;
            return;
        }
        if let Some(safety) = &mut self.safety {
            if state.step == 0 {
                safety.states.clear();
            }
            let due = safety
                .states
                .last()
                .is_none_or(|(t, _)| state.time >= t + safety.every - 1e-9);
            if due && state.done == 0 {
                safety
                    .states
                    .push((state.time, state.observation().to_vec()));
            }
        }
    }

    /// The safety term of the episode just ended, into the model.
    fn refresh_safety(&mut self) -> Result<(), NodeError> {
        let Some(safety) = &mut self.safety else {
            return Ok(());
        };
        if safety.states.is_empty() {
            return Ok(());
        }
        let term = (safety.hook)(&safety.states)
            .map_err(|e| NodeError::new("learner", format!("the safety term: {e}")))?;
        self.learner
            .refresh_safety(term)
            .map_err(|e| NodeError::new("learner", format!("the safety update: {e}")))
    }

    /// The reference's value at time `t` of the episode: what a direction is taken relative
    /// to ("more than you gave me"), the last reference published, linearly interpolated
    /// between its knots. It is what the controller is asked to realise: the swarm's PDPs as
    /// applied, the velocity a DMC task's loop drives its measured velocity to.
    fn run_at(&self, t: f64) -> Option<Vec<f64>> {
        let (times, means) = self.published.as_ref()?;
        let (a, b, w) = between_knots(times, t);
        Some(
            means[a]
                .iter()
                .zip(&means[b])
                .map(|(a, b)| a + w * (b - a))
                .collect(),
        )
    }

    /// Answers feedback message `feedback` with `status`.
    fn ack(&mut self, feedback: &Feedback, status: AckStatus) -> Result<(), NodeError> {
        if matches!(status, AckStatus::Refused | AckStatus::RateLimited) {
            self.counts.refused_feedback += 1;
        }
        let ack = Ack {
            run_id: self.run_id,
            source: feedback.source,
            sequence: feedback.sequence,
            status: status as u32,
            episode: feedback.episode,
            items: self.learner.log().records().len() as u64,
            reference_version: self.version
                + u64::from(status != AckStatus::Accepted || !self.interactive),
        };
        self.acks.send(ack).map(|_| ()).map_err(link_error)
    }

    fn take(&mut self, feedback: &Feedback) -> Result<(), NodeError> {
        self.take_one(feedback)?;
        self.persist()
    }

    fn take_one(&mut self, feedback: &Feedback) -> Result<(), NodeError> {
        let valid = feedback.validate(&self.expect());
        if valid.is_ok() && self.sequences.seen(feedback.source, feedback.sequence) {
            return self.ack(feedback, AckStatus::Duplicate);
        }
        let checked =
            valid.and_then(|()| self.sequences.accept(feedback.source, feedback.sequence));
        if checked.is_err() {
            return self.ack(feedback, AckStatus::Refused);
        }
        if feedback.is_end_of_episode() {
            self.refresh_safety()?;
            if !self.interactive || self.safety.is_some() {
                self.publish()?;
            }
            return self.ack(feedback, AckStatus::EpisodeEnd);
        }
        // A source's items come at least `Ack::SPACING` s of episode time apart (a person's
        // answers do; a flood does not), so a flood costs a check each, not a fit each.
        let slot = (feedback.episode, feedback.time);
        if let Some(&(episode, time)) = self.last_item.get(&feedback.source)
            && episode == slot.0
            && (slot.1 - time).abs() < Ack::SPACING
        {
            self.counts.rate_limited += 1;
            return self.ack(feedback, AckStatus::RateLimited);
        }
        let said = feedback.said().map_err(|e| NodeError::new("learner", e))?;
        let observed = said
            .into_iter()
            .map(|(i, what)| {
                let preference = match what {
                    Said::Increase => Preference::Direction(Direction::Increase),
                    Said::Keep => Preference::Direction(Direction::Keep),
                    Said::Decrease => Preference::Direction(Direction::Decrease),
                    Said::Value(v) => Preference::Value(v),
                };
                (i, preference)
            })
            .collect();
        let item = FeedbackItem {
            t: feedback.time,
            observed,
        };
        let run_at = self.run_at(feedback.time);
        let from = Some((feedback.source, feedback.sequence));
        match self.learner.receive_from(item, run_at.as_deref(), from) {
            Ok(_) => {
                self.counts.accepted += 1;
                self.last_item.insert(feedback.source, slot);
                if self.interactive {
                    self.publish()?;
                }
                self.ack(feedback, AckStatus::Accepted)
            }
            Err(crate::LearnerError::Feedback(_)) => self.ack(feedback, AckStatus::Refused),
            Err(e) => Err(NodeError::new("learner", e)),
        }
    }
}

impl<S: Service> PipelineNode for LearnerNode<S> {
    fn name(&self) -> &str {
        "learner"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let mut worked = false;
        let (controlled, stop) = stop_requested(&self.control, self.run_id).map_err(link_error)?;
        if stop {
            return Ok(Progress::Finished);
        }
        worked |= controlled;
        // A feedback item refers to a state that was sent before it: take in every state that
        // has arrived before each item (between processes, more may come in the meantime).
        loop {
            while let Some(state) = self.states.receive().map_err(link_error)? {
                worked = true;
                self.watch(&state);
            }
            let Some(feedback) = self.feedback.receive().map_err(link_error)? else {
                break;
            };
            worked = true;
            self.take(&feedback)?;
        }
        if worked {
            Ok(Progress::Worked)
        } else {
            // Idle: let subscribers that joined late have the latest reference.
            self.references.update_connections().map_err(link_error)?;
            Ok(Progress::Waiting)
        }
    }
}
