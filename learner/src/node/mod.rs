//! The learner on the pipeline: partial feedback in, through the durable log and the GPLVM, the
//! predicted PDP trajectory out as a [`Reference`].
//!
//! Every message is checked first; a bad one is counted and never acted on, and a flood is held
//! by the rate limit ([`crate::limit`]) at a check per message. What the node takes in and
//! refuses is its tally ([`crate::tally`]), kept in its state file; once it has seen an
//! episode's last state and every message that had arrived by then, it sends the episode's
//! [`Tally`], and the coordinator closes the episode only then. In deterministic
//! mode a new reference goes out when a source says it has finished an episode (its
//! end-of-episode word, which arrives after all its feedback about it), so a run is the same
//! however the processes are scheduled; in interactive mode, after every item the model takes
//! in — after the first part of its update, or an interim model where the item calls for a
//! refit — and again when the update, run between messages, is done. Before any feedback the
//! reference is every PDP at its default.

use auc_ipc::link::{
    ACK, CONTROL, FEEDBACK, Inbox, Link, Outbox, REFERENCE, SAFE, SIM_STATE, Service, TALLY, Wakeup,
};
use auc_ipc::message::{
    Ack, AckStatus, Control, Expect, Feedback, MAX_KNOTS, MAX_PDPS, Reference, RunDomain, Safe,
    Sequences, SimState, Tally, between_knots, fill,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress, stop_requested};
use auc_ipc::ports::{Ports, Wakeups};

use crate::SafetyTerm;
use crate::feedback::{FeedbackItem, Origin};
use crate::learner::Learner;
use crate::limit::{LimitState, RateLimit};
use crate::tally::FeedbackTally;

/// The node's name in its errors and the run's counts.
const NODE: &str = "learner";

/// In interactive mode, the iterations of a new item's warm-started update run before the
/// reference goes out (a person sees the robot answer within a fraction of the update; a refit
/// answers with an interim model), and those run at a time between messages — on each of a
/// refit's starts — until the update is done and the reference goes out again
/// ([`Learner::respond_after`]).
pub const INTERACTIVE_PART: usize = 20;

/// Knots of the reference the pipeline's learner sends: evenly spaced over the episode, its
/// first and last moments included ([`knot_times`]).
pub const KNOTS: usize = 61;

/// The times of a reference's `knots` knots (at least 2) over an episode of `duration` seconds:
/// evenly spaced, its first and last moments included.
pub fn knot_times(duration: f64, knots: usize) -> Vec<f64> {
    (0..knots)
        .map(|k| duration * k as f64 / (knots - 1) as f64)
        .collect()
}

/// What the node keeps across a restart of its process (the model, and the items it took in,
/// are rebuilt from the log). Written when the node starts and after every message, before the
/// message is answered.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NodeState {
    /// The version of the last reference published.
    pub version: u64,
    /// That reference: knot times and means.
    pub published: Option<(Vec<f64>, Vec<Vec<f64>>)>,
    /// Per source, the smallest sequence number still acceptable.
    pub sequences: std::collections::BTreeMap<u64, u64>,
    /// The rate limit's buckets, as of the log's first `logged` items.
    pub limit: LimitState,
    /// Log items the rate limit and the tally have counted.
    pub logged: usize,
    /// The latest episode whose last state the node has seen.
    pub ended: Option<u32>,
    /// What it took in and refused.
    pub tally: FeedbackTally,
    /// Answers sent before this state was written.
    pub acks_sent: u64,
}

/// A published reference as the node keeps it: knot times and means.
type Knots = (Vec<f64>, Vec<Vec<f64>>);

/// An episode's states as [`LearnerNode::relative_to_applied`] keeps them.
type AppliedLog = auc_ipc::journal::AppliedStates;

/// The safety term's weights, and the anchors the controller sent: `p_safe` at its states,
/// by episode and step.
struct Safety<S: Service> {
    /// The controller's anchors (opened only with safety on: a run without it opens no more
    /// topics than before).
    inbox: Inbox<S, Safe>,
    lambda: f64,
    epsilon: f64,
    anchors: std::collections::BTreeMap<(u32, u32), crate::SafetyAnchor>,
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
    tallies: Outbox<S, Tally>,
    limit: RateLimit,
    wakeups: Wakeups<S>,
    sequences: Sequences,
    /// The last reference published: knot times and means.
    published: Option<(Vec<f64>, Vec<Vec<f64>>)>,
    /// The first reference this process published, and whether directions are taken
    /// relative to it instead of the last (Table 5.2's user judges the initial behaviour).
    first: (Option<Knots>, bool),
    safety: Option<Safety<S>>,
    state_file: Option<std::path::PathBuf>,
    version: u64,
    tally: FeedbackTally,
    /// The latest episode whose last state the node has seen.
    ended: Option<u32>,
    /// The last [`Tally`] sent: episode and count.
    told: Option<(u32, u64)>,
    /// Answers sent over the run (a restart's predecessors included).
    acks_sent: u64,
    /// A restarted node's sources whose messages it has not yet had in order: the sequence
    /// number it waits for of each.
    recovering: std::collections::BTreeMap<u64, u64>,
    /// Where directions are taken relative to the PDPs applied (a shielded swarm): the
    /// current episode's states, time and applied PDPs, in order.
    applied: Option<AppliedLog>,
    /// Whether this node took up a dead one's state file.
    restored: bool,
}

impl<S: Service> std::fmt::Debug for LearnerNode<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LearnerNode")
            .field("run_id", &self.run_id)
            .field("version", &self.version)
            .field("tally", &self.tally)
            .finish_non_exhaustive()
    }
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
        let mut learner = learner;
        if interactive {
            learner.respond_after(Some(INTERACTIVE_PART));
        }
        let mut ports = Ports::new(link, NODE);
        let mut node = Self {
            feedback: ports.inbox(&FEEDBACK)?,
            states: ports.inbox(&SIM_STATE)?,
            control: ports.inbox(&CONTROL)?,
            references: ports.outbox(&REFERENCE)?,
            acks: ports.outbox(&ACK)?,
            tallies: ports.outbox(&TALLY)?,
            limit: RateLimit::new(learner.config().feedback_limit()),
            wakeups: ports.wakeups(),
            learner,
            run_id,
            domain,
            interactive,
            knots: knots.clamp(2, MAX_KNOTS),
            sequences: Sequences::default(),
            published: None,
            first: (None, false),
            safety: None,
            version: 0,
            tally: FeedbackTally::default(),
            ended: None,
            told: None,
            acks_sent: 0,
            recovering: std::collections::BTreeMap::new(),
            applied: None,
            restored: false,
            state_file,
        };
        node.restored = node.restore()?;
        if !node.restored {
            node.publish()?;
        }
        // From here on a state file exists: a process that dies before its first message has
        // one to take up.
        node.persist()?;
        Ok(node)
    }

    /// Takes the topics' wake-ups out, for [`auc_ipc::node::run_process`] to sleep on while it
    /// steps the node.
    pub fn take_wakeups(&mut self) -> Vec<Wakeup<S>> {
        self.wakeups.take()
    }

    /// What the node has taken in and refused over the run (a restart's predecessors
    /// included).
    pub fn tally(&self) -> &FeedbackTally {
        &self.tally
    }

    /// The learner (log and model).
    pub fn learner(&self) -> &Learner {
        &self.learner
    }

    /// The reference's knot times.
    pub fn knot_times(&self) -> Vec<f64> {
        knot_times(self.domain.duration, self.knots)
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
            .map_err(|e| NodeError::new(NODE, format!("predicting the reference: {e}")))?;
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
            times: fill::<MAX_KNOTS>("times", &times).map_err(NodeError::of(NODE))?,
            mean,
            var,
        };
        reference
            .validate(&self.expect())
            .map_err(|e| NodeError::new(NODE, format!("its own reference: {e}")))?;
        self.references
            .send(reference)
            .map_err(NodeError::of(NODE))?;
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
        if self.first.0.is_none() {
            self.first.0 = self.published.clone();
        }
        Ok(())
    }

    /// Takes every direction relative to the first reference published — the behaviour the
    /// run started from — instead of the last: for a user who judges that initial behaviour
    /// whatever the robot flies now (Table 5.2's ablation).
    pub fn judging_the_first_reference(mut self) -> Self {
        self.first.1 = true;
        self
    }

    /// Takes every direction relative to the PDPs the plant applied at the moment it is about
    /// (the simulator's states), not to the reference: where a shield in the controller
    /// applied other PDPs than the reference, the user's "more" is about those. A moment of
    /// an episode whose states the node has not seen falls back to the reference.
    ///
    /// A node that took up a dead one's state ([`Self::resumable`]) has missed the states sent
    /// while no process was there: given the simulator's journal (its file and control
    /// timestep), it reads the current episode's applied PDPs back from it
    /// ([`auc_ipc::journal::applied_in_last_episode`]); the states it receives from then on,
    /// the journal's last ones again among them, are kept once.
    ///
    /// # Errors
    /// A journal that cannot be read.
    pub fn relative_to_applied(
        mut self,
        sim_journal: Option<(&std::path::Path, f64)>,
    ) -> Result<Self, NodeError> {
        let recalled = match sim_journal {
            Some((path, control_timestep)) if self.restored => {
                auc_ipc::journal::applied_in_last_episode(
                    path,
                    &self.domain.specs,
                    control_timestep,
                )
                .map_err(NodeError::of(NODE))?
            }
            _ => None,
        };
        self.applied = Some(recalled.unwrap_or((0, Vec::new())));
        Ok(self)
    }

    /// The PDPs applied at time `t` of episode `episode`: those of the latest state at or
    /// before it (the first state's before the first).
    fn applied_at(&self, episode: u32, t: f64) -> Option<Vec<f64>> {
        let (seen, states) = self.applied.as_ref()?;
        if *seen != episode || states.is_empty() {
            return None;
        }
        let after = states.partition_point(|(time, _)| *time <= t);
        Some(states[after.saturating_sub(1)].1.clone())
    }

    /// Takes up the state a previous process of this node left; whether there was one.
    fn restore(&mut self) -> Result<bool, NodeError> {
        let Some(path) = &self.state_file else {
            return Ok(false);
        };
        if !path.exists() {
            return Ok(false);
        }
        let state = read_state(path).map_err(NodeError::of(NODE))?;
        self.version = state.version;
        self.published = state.published;
        self.ended = state.ended;
        self.tally = state.tally;
        self.acks_sent = state.acks_sent;
        // The log is ahead of the state file when the process died between taking an item in
        // and writing the file (during the fit): the log's word is final. The items taken in
        // are counted from the log, and the rate limit goes on over those it had not counted.
        let mut next = state.sequences;
        self.tally.accepted.clear();
        self.limit = RateLimit::resume(self.learner.config().feedback_limit(), state.limit);
        for (k, record) in self.learner.log().records().iter().enumerate() {
            let Some(from) = record.from else { continue };
            let n = next.entry(from.source).or_insert(0);
            *n = (*n).max(from.sequence + 1);
            self.tally.accept(from.episode, from.source);
            if k >= state.logged {
                self.limit.admit(from.source, (from.episode, record.item.t));
            }
        }
        self.recovering = next.clone();
        self.sequences = Sequences::resume(next);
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
            limit: self.limit.state().clone(),
            logged: self.learner.log().records().len(),
            ended: self.ended,
            tally: self.tally.clone(),
            acks_sent: self.acks_sent,
        };
        let fail = |e: &dyn std::fmt::Display| {
            NodeError::new(NODE, format!("writing {}: {e}", path.display()))
        };
        if let Some(folder) = path.parent() {
            std::fs::create_dir_all(folder).map_err(|e| fail(&e))?;
        }
        let tmp = path.with_extension("tmp");
        let text = serde_json::to_string(&state).map_err(|e| fail(&e))?;
        std::fs::write(&tmp, text).map_err(|e| fail(&e))?;
        std::fs::rename(&tmp, path).map_err(|e| fail(&e))
    }

    /// At the end of every episode from now on, the safety term `λ Σ max(ε, |p − p_safe|)`
    /// anchored at the `p_safe` the controller sent over the episode ([`Safe`]) updates the
    /// model before the next reference goes out.
    ///
    /// # Errors
    /// The anchors' topic that cannot be opened.
    pub fn with_safety(
        mut self,
        (lambda, epsilon): (f64, f64),
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        let mut ports = Ports::new(link, NODE);
        let inbox = ports.inbox(&SAFE)?;
        self.wakeups.extend(ports.wakeups());
        self.safety = Some(Safety {
            inbox,
            lambda,
            epsilon,
            anchors: std::collections::BTreeMap::new(),
        });
        Ok(self)
    }

    /// Takes in one of the controller's anchors (the first copy of each state's).
    fn take_anchor(&mut self, safe: &Safe) {
        if safe.validate(&self.expect()).is_err() {
            self.tally.refused_states += 1;
            return;
        }
        if let Some(safety) = &mut self.safety {
            safety
                .anchors
                .entry((safe.episode, safe.step))
                .or_insert_with(|| (safe.time, safe.values()));
        }
    }

    /// Watches every state that has arrived; whether there was one.
    fn watch_arrived(&mut self) -> Result<bool, NodeError> {
        let mut any = false;
        while let Some(state) = self.states.receive().map_err(NodeError::of(NODE))? {
            any = true;
            self.watch(&state)?;
        }
        Ok(any)
    }

    fn watch(&mut self, state: &SimState) -> Result<(), NodeError> {
        if state.validate(&self.expect()).is_err() {
            self.tally.refused_states += 1;
            return Ok(());
        }
        if let Some((episode, states)) = &mut self.applied {
            if *episode != state.episode {
                *episode = state.episode;
                states.clear();
            }
            // A state sent again (a restarted simulator) is kept once.
            if states.last().is_none_or(|(t, _)| state.time > *t) {
                states.push((state.time, state.applied_pdps().to_vec()));
            }
        }
        if state.done == 1 && self.ended.is_none_or(|e| state.episode > e) {
            self.ended = Some(state.episode);
            self.persist()?;
        }
        Ok(())
    }

    /// The safety term of episode `episode`, just ended, into the model; its anchors (and any
    /// older) are dropped.
    fn refresh_safety(&mut self, episode: u32) -> Result<(), NodeError> {
        let Some(safety) = &mut self.safety else {
            return Ok(());
        };
        let later = safety.anchors.split_off(&(episode + 1, 0));
        let anchors: Vec<(f64, Vec<Option<f64>>)> = std::mem::replace(&mut safety.anchors, later)
            .into_iter()
            .filter(|((e, _), _)| *e == episode)
            .map(|(_, anchor)| anchor)
            .collect();
        if anchors.is_empty() {
            return Ok(());
        }
        let term = SafetyTerm {
            lambda: safety.lambda,
            epsilon: safety.epsilon,
            anchors,
        };
        self.learner
            .refresh_safety(term)
            .map_err(|e| NodeError::new(NODE, format!("the safety update: {e}")))
    }

    /// The reference's value at time `t` of the episode: what a direction is taken relative
    /// to ("more than you gave me"), the last reference published, linearly interpolated
    /// between its knots. It is what the controller is asked to realise: the swarm's PDPs as
    /// applied, the velocity a DMC task's loop drives its measured velocity to.
    fn run_at(&self, t: f64) -> Option<Vec<f64>> {
        let (times, means) = match self.first {
            (Some(ref first), true) => first,
            _ => self.published.as_ref()?,
        };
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
        let ack = Ack {
            run_id: self.run_id,
            source: feedback.source,
            sequence: feedback.sequence,
            status: status as u32,
            episode: feedback.episode,
            items: self.learner.log().records().len() as u64,
            reference_version: self.version
                + u64::from(status != AckStatus::Accepted || !self.interactive),
            serial: self.acks_sent + 1,
        };
        self.acks.send(ack).map_err(NodeError::of(NODE))?;
        self.acks_sent += 1;
        Ok(())
    }

    /// Tells the coordinator what the node took in about `episode`, unless it has said so
    /// already.
    fn tell(&mut self, episode: u32) -> Result<(), NodeError> {
        let accepted = self.tally.accepted_in(episode);
        if self.told == Some((episode, accepted)) {
            return Ok(());
        }
        let tally = Tally {
            run_id: self.run_id,
            accepted,
            items: self.learner.log().records().len() as u64,
            episode,
            reserved: 0,
        };
        self.tallies.send(tally).map_err(NodeError::of(NODE))?;
        self.told = Some((episode, accepted));
        Ok(())
    }

    /// Handles one feedback message: the node's state is on disk before the answer goes out,
    /// so no sender hears of anything a restarted node would not know.
    fn take(&mut self, feedback: &Feedback) -> Result<(), NodeError> {
        if self.ahead_of_a_gap(feedback) {
            self.tally.held_back += 1;
            return Ok(());
        }
        let status = self.take_one(feedback)?;
        self.persist()?;
        self.ack(feedback, status)
    }

    /// Whether `feedback` comes after a gap in what a restarted node expects of its source: a
    /// message the sender sent before it heard the new node greet (once subscribed, the node
    /// can receive before it greets), ahead of those it will now send again. Left unanswered
    /// and uncounted — the sender sends it again after the gap — so the node takes every
    /// source's messages in the order they were sent; the first in order ends the wait.
    fn ahead_of_a_gap(&mut self, feedback: &Feedback) -> bool {
        let Some(&expected) = self.recovering.get(&feedback.source) else {
            return false;
        };
        if feedback.sequence > expected && feedback.validate(&self.expect()).is_ok() {
            return true;
        }
        if feedback.sequence == expected {
            self.recovering.remove(&feedback.source);
        }
        false
    }

    fn take_one(&mut self, feedback: &Feedback) -> Result<AckStatus, NodeError> {
        if feedback.validate(&self.expect()).is_err() {
            self.tally.refused.malformed += 1;
            return Ok(AckStatus::Refused);
        }
        // A valid message not after its source's last is one handled already (a sender
        // repeating what a restarted node may have missed).
        if self
            .sequences
            .accept(feedback.source, feedback.sequence)
            .is_err()
        {
            self.tally.duplicates += 1;
            return Ok(AckStatus::Duplicate);
        }
        if feedback.is_end_of_episode() {
            self.tally.episode_ends += 1;
            self.refresh_safety(feedback.episode)?;
            // The coordinator hears what the episode gave before the reference fitted to it.
            if self.ended == Some(feedback.episode) {
                self.tell(feedback.episode)?;
            }
            if !self.interactive || self.safety.is_some() {
                self.publish()?;
            }
            return Ok(AckStatus::EpisodeEnd);
        }
        // A flood — from one source or many — costs a check each, not a fit each.
        if !self
            .limit
            .admit(feedback.source, (feedback.episode, feedback.time))
        {
            self.tally.refused.rate_limited += 1;
            return Ok(AckStatus::RateLimited);
        }
        let said = feedback.preferences().map_err(NodeError::of(NODE))?;
        let observed = said.into_iter().collect();
        let item = FeedbackItem {
            t: feedback.time,
            observed,
        };
        let moment = self.learner.moment_of(feedback.time);
        let run_at = match self.first.1 {
            true => None,
            false => self.applied_at(feedback.episode, moment),
        }
        .or_else(|| self.run_at(moment));
        let from = Some(Origin {
            source: feedback.source,
            sequence: feedback.sequence,
            episode: feedback.episode,
        });
        match self.learner.receive_from(item, run_at.as_deref(), from) {
            Ok(_) => {
                self.tally.accept(feedback.episode, feedback.source);
                if self.interactive {
                    self.publish()?;
                }
                Ok(AckStatus::Accepted)
            }
            Err(crate::LearnerError::Feedback(_)) => {
                self.tally.refused.unusable += 1;
                Ok(AckStatus::Refused)
            }
            Err(e) => Err(NodeError::new(NODE, e)),
        }
    }
}

/// The state a learner node left in `path`.
///
/// # Errors
/// A file that cannot be read, or does not hold a node's state.
pub fn read_state(path: &std::path::Path) -> Result<NodeState, String> {
    let text =
        std::fs::read_to_string(path).map_err(|e| format!("reading {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

impl<S: Service> PipelineNode for LearnerNode<S> {
    fn name(&self) -> &str {
        NODE
    }

    fn refused(&self) -> u64 {
        let r = &self.tally.refused;
        r.malformed + r.unusable + r.rate_limited + self.tally.refused_states
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let mut worked = false;
        // A feedback item refers to a state that was sent before it: take in every state that
        // has arrived before each item (between processes, more may come in the meantime).
        // A stop is looked for before each item, so a queue of them does not hold it up.
        loop {
            let (controlled, stop) =
                stop_requested(&self.control, self.run_id).map_err(NodeError::of(NODE))?;
            if stop {
                self.persist()?;
                return Ok(Progress::Finished);
            }
            worked |= controlled;
            worked |= self.watch_arrived()?;
            while let Some(safe) = match &self.safety {
                Some(safety) => safety.inbox.receive().map_err(NodeError::of(NODE))?,
                None => None,
            } {
                worked = true;
                self.take_anchor(&safe);
            }
            let Some(feedback) = self.feedback.receive().map_err(NodeError::of(NODE))? else {
                break;
            };
            worked = true;
            if self.applied.is_some() {
                // The state an item is about was sent before the item: between processes it
                // may have arrived only since the look above. Its applied PDPs are needed.
                self.watch_arrived()?;
            }
            self.take(&feedback)?;
        }
        // Every message that had arrived is in: what the latest finished episode gave.
        if let Some(episode) = self.ended {
            self.tell(episode)?;
        }
        if !worked && self.learner.updating() {
            // Between messages: the rest of an item's update, then its reference.
            let done = self
                .learner
                .continue_update(INTERACTIVE_PART)
                .map_err(|e| NodeError::new(NODE, format!("the update: {e}")))?;
            if done {
                self.publish()?;
                // The version a restart takes up from.
                self.persist()?;
            }
            worked = true;
        }
        if worked {
            Ok(Progress::Worked)
        } else {
            // Idle: let subscribers that joined late have the latest reference.
            self.references
                .update_connections()
                .map_err(NodeError::of(NODE))?;
            Ok(Progress::Waiting)
        }
    }
}

#[cfg(test)]
mod tests;
