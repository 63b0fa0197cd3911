//! The controller on the pipeline: the learner's reference in, one command per simulator state
//! out. The reference flown is the latest that has arrived (in deterministic mode one per
//! episode: the coordinator starts an episode only once the reference fitted to the last has
//! arrived; in interactive mode a newer one is taken up at the next state), cut into
//! piecewise-constant segments ([`crate::schedule`]).
//!
//! What turns a segment into a command is a [`Tracking`] ([`crate::tracking`]): MRAC on the
//! swarm's measured geometry, the behaviour policy with an MRAC-adapted velocity command for
//! the DMC tasks.

use auc_ipc::journal::{self, Journal, StateEntry};
use auc_ipc::link::{
    COMMAND, CONTROL, Inbox, Link, Outbox, REFERENCE, SAFE, SIM_STATE, Service, Wakeup,
};
use auc_ipc::message::{
    Command, Control, Expect, MAX_ACTION, MAX_PDPS, Reference, RunDomain, Safe, SimState, fill,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress, stop_requested};
use auc_ipc::ports::{Ports, Wakeups};

use crate::safety::SafetyModel;
use crate::schedule::{ReferenceSegment, piecewise_constant, segment_at};

/// The node's name in its errors and the run's counts.
const NODE: &str = "controller";
pub use crate::tracking::{ReferenceFollower, Tracking};

/// How the reference is cut into segments.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segmenting {
    /// The shortest segment (s).
    pub min_duration: f64,
    /// How far the reference must move (in any PDP) before a new segment starts.
    pub tolerance: f64,
}

/// The controller node.
pub struct ControllerNode<S: Service> {
    tracking: Box<dyn Tracking>,
    run_id: u64,
    domain: RunDomain,
    segmenting: Segmenting,
    states: Inbox<S, SimState>,
    references: Inbox<S, Reference>,
    control: Inbox<S, Control>,
    commands: Outbox<S, Command>,
    /// With safety on: the model, the anchors' cadence this episode, and their topic (opened
    /// only then: a run without safety opens no more topics than before).
    safety: Option<(Anchoring, Outbox<S, Safe>)>,
    wakeups: Wakeups<S>,
    latest: Option<Reference>,
    episode: Option<(u32, Vec<ReferenceSegment>, u64)>,
    /// A state that came before any reference (between processes, the learner's first may
    /// still be on its way): answered once one is in.
    early: Option<SimState>,
    /// The last command sent.
    answered: Option<Command>,
    journal: Option<Journal>,
    /// A restart's states to answer again before going on, and whether it is doing so.
    replay: Vec<SimState>,
    replaying: bool,
    refused: u64,
}

/// The safety model and where its anchors stand: one at the episode's first state answered,
/// then one every `every` seconds — of the states at risk only, where `rule` says so.
struct Anchoring {
    model: SafetyModel,
    every: f64,
    rule: AnchorRule,
    /// The last anchor: episode and time.
    last: Option<(u32, f64)>,
}

/// Which states the safety term is anchored at: every one (no thresholds), or those whose
/// smallest drone–drone or drone–obstacle clearance is under its threshold (m) — where the
/// swarm came close to a collision, so the term pulls the reference toward `p_safe` there and
/// leaves it to the user's answers elsewhere.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AnchorRule {
    /// `(drone–drone, drone–obstacle)` clearances under which a state is at risk.
    pub below: Option<(f64, f64)>,
}

impl AnchorRule {
    /// Whether `state` is one to anchor at.
    pub fn at_risk(&self, state: &SimState) -> bool {
        self.below.is_none_or(|(agents, obstacles)| {
            state.min_agent_distance < agents || state.min_obstacle_distance < obstacles
        })
    }
}

impl<S: Service> std::fmt::Debug for ControllerNode<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControllerNode")
            .field("run_id", &self.run_id)
            .field("refused", &self.refused)
            .finish_non_exhaustive()
    }
}

impl<S: Service> ControllerNode<S> {
    /// The node for run `run_id`, commanding through `tracking`.
    ///
    /// # Errors
    /// A topic that cannot be opened.
    pub fn new(
        tracking: Box<dyn Tracking>,
        run_id: u64,
        domain: RunDomain,
        segmenting: Segmenting,
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        let mut ports = Ports::new(link, NODE);
        Ok(Self {
            states: ports.inbox(&SIM_STATE)?,
            references: ports.inbox(&REFERENCE)?,
            control: ports.inbox(&CONTROL)?,
            commands: ports.outbox(&COMMAND)?,
            safety: None,
            wakeups: ports.wakeups(),
            tracking,
            run_id,
            domain,
            segmenting,
            latest: None,
            episode: None,
            early: None,
            answered: None,
            journal: None,
            replay: Vec::new(),
            replaying: false,
            refused: 0,
        })
    }

    /// Control steps its tracking's shield has acted on so far ([`Tracking::shielded_steps`]).
    pub fn shielded_steps(&self) -> u64 {
        self.tracking.shielded_steps()
    }

    /// Takes the topics' wake-ups out, for [`auc_ipc::node::run_process`] to sleep on while it
    /// steps the node.
    pub fn take_wakeups(&mut self) -> Vec<Wakeup<S>> {
        self.wakeups.take()
    }

    fn expect(&self) -> Expect<'_> {
        self.domain.expect(self.run_id)
    }

    fn segments(&self, reference: &Reference) -> Result<Vec<ReferenceSegment>, NodeError> {
        let values: Vec<Vec<f64>> = (0..reference.knot_len as usize)
            .map(|k| reference.knot(k).0.to_vec())
            .collect();
        piecewise_constant(
            reference.times(),
            &values,
            self.segmenting.min_duration,
            self.segmenting.tolerance,
        )
        .map_err(|e| NodeError::new(NODE, format!("cutting the reference: {e}")))
    }

    fn command(&mut self, state: &SimState) -> Result<(), NodeError> {
        if state.validate(&self.expect()).is_err() {
            self.refused += 1;
            return Ok(());
        }
        if state.done == 1 {
            return Ok(());
        }
        // A state answered already (a restarted simulator publishes its episode again): the
        // last one gets the same command again, the tracking untouched; earlier ones nothing.
        if let Some(answer) = self.answered
            && answer.episode == state.episode
            && state.step <= answer.step
        {
            if state.step == answer.step {
                self.commands.send(answer).map_err(NodeError::of(NODE))?;
            }
            return Ok(());
        }
        if self.episode.as_ref().map(|e| e.0) != Some(state.episode) {
            let Some(reference) = self.latest else {
                self.early = Some(*state);
                return Ok(());
            };
            let segments = self.segments(&reference)?;
            self.episode = Some((state.episode, segments, reference.version));
            self.tracking.start_episode();
        }
        // A newer reference during the episode (interactive mode: one after every item) is
        // flown from the next state on. In deterministic mode none comes mid-episode: the
        // learner publishes after the user's end-of-episode word, sent on the last state.
        if let (Some(latest), Some((_, _, flying))) = (self.latest, &self.episode)
            && latest.version > *flying
        {
            let segments = self.segments(&latest)?;
            self.episode = Some((state.episode, segments, latest.version));
        }
        let Some((_, segments, _)) = &self.episode else {
            return Ok(());
        };
        let segment = segment_at(segments, state.time)
            .or(segments.last())
            .cloned()
            .ok_or_else(|| NodeError::new(NODE, "the reference has no segment"))?;
        self.journal_state(state)?;
        self.anchor(state)?;
        let (action, pdps) = self
            .tracking
            .act(state, &segment)
            .map_err(NodeError::of(NODE))?;
        let command = Command {
            run_id: self.run_id,
            episode: state.episode,
            step: state.step,
            action_len: action.len() as u32,
            pdp_len: pdps.len() as u32,
            action: fill::<MAX_ACTION>("action", &action).map_err(NodeError::of(NODE))?,
            pdps: fill::<MAX_PDPS>("pdps", &pdps).map_err(NodeError::of(NODE))?,
        };
        self.answered = Some(command);
        if self.replaying {
            return Ok(());
        }
        self.commands.send(command).map_err(NodeError::of(NODE))?;
        Ok(())
    }

    /// Sends the safety model's `p_safe` at the states it answers, one every `every` seconds of
    /// an episode from its first (the anchors of the learner's safety term) — of the states
    /// `rule` counts as at risk only, where it has thresholds — each before the state's command:
    /// by the time the learner hears the episode has ended, it holds them all.
    ///
    /// # Errors
    /// The anchors' topic that cannot be opened.
    pub fn with_safety(
        mut self,
        (model, every, rule): (SafetyModel, f64, AnchorRule),
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        let outbox = Ports::new(link, NODE).outbox(&SAFE)?;
        let anchoring = Anchoring {
            model,
            every,
            rule,
            last: None,
        };
        self.safety = Some((anchoring, outbox));
        Ok(self)
    }

    /// With safety on, `p_safe` at `state` where an anchor is due (not sent while a restart
    /// answers its journal again: the learner has those).
    fn anchor(&mut self, state: &SimState) -> Result<(), NodeError> {
        let Some((anchoring, outbox)) = &mut self.safety else {
            return Ok(());
        };
        let due = state.done == 0
            && anchoring.rule.at_risk(state)
            && anchoring.last.is_none_or(|(episode, t)| {
                episode != state.episode || state.time >= t + anchoring.every - 1e-9
            });
        if !due {
            return Ok(());
        }
        anchoring.last = Some((state.episode, state.time));
        let p_safe: Vec<Option<f64>> = anchoring
            .model
            .p_safe(state.observation())
            .map_err(NodeError::of(NODE))?
            .into_iter()
            .map(Some)
            .collect();
        let safe = Safe::new(
            self.run_id,
            (state.episode, state.step, state.time),
            &p_safe,
        )
        .map_err(NodeError::of(NODE))?;
        if !self.replaying {
            outbox.send(safe).map_err(NodeError::of(NODE))?;
        }
        Ok(())
    }

    /// Keeps a journal of the states it answers in `path`. Where it exists already, this node
    /// is a restart of one that died: once the reference is in, it answers the journal's last
    /// episode again without sending (the same tracking state, to the bit), and goes on.
    ///
    /// # Errors
    /// A journal that cannot be read or written.
    pub fn with_journal(mut self, path: &std::path::Path) -> Result<Self, NodeError> {
        let fail = |e: &dyn std::fmt::Display| NodeError::new(NODE, e);
        let entries: Vec<StateEntry> = journal::read(path).map_err(|e| fail(&e))?;
        if let Some(last) = entries.last() {
            let episode = last.episode;
            for e in entries.iter().filter(|e| e.episode == episode) {
                self.replay
                    .push(e.state(self.run_id).map_err(|e| fail(&e))?);
            }
        }
        self.journal = Some(Journal::open(path).map_err(|e| fail(&e))?);
        Ok(self)
    }

    fn journal_state(&mut self, state: &SimState) -> Result<(), NodeError> {
        match &mut self.journal {
            Some(journal) if !self.replaying => journal
                .append(&StateEntry::of(state, false))
                .map_err(NodeError::of(NODE)),
            _ => Ok(()),
        }
    }

    /// Answers the journal's states (a restart), once the reference is in.
    fn catch_up(&mut self) -> Result<(), NodeError> {
        if self.replay.is_empty() || self.latest.is_none() {
            return Ok(());
        }
        self.replaying = true;
        for state in std::mem::take(&mut self.replay) {
            self.command(&state)?;
        }
        self.replaying = false;
        Ok(())
    }
}

impl<S: Service> PipelineNode for ControllerNode<S> {
    fn name(&self) -> &str {
        NODE
    }

    fn refused(&self) -> u64 {
        self.refused
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let mut worked = false;
        let (controlled, stop) =
            stop_requested(&self.control, self.run_id).map_err(NodeError::of(NODE))?;
        if stop {
            return Ok(Progress::Finished);
        }
        worked |= controlled;
        while let Some(reference) = self.references.receive().map_err(NodeError::of(NODE))? {
            worked = true;
            let newer = self.latest.is_none_or(|l| reference.version > l.version);
            let again = self.latest == Some(reference);
            if reference.validate(&self.expect()).is_ok() && newer {
                self.latest = Some(reference);
            } else if !again {
                // The latest again is no news (iceoryx2 hands the latest to a subscriber as
                // connections change); anything else not newer is refused.
                self.refused += 1;
            }
        }
        self.catch_up()?;
        if self.latest.is_some()
            && let Some(state) = self.early.take()
        {
            worked = true;
            self.command(&state)?;
        }
        while let Some(state) = self.states.receive().map_err(NodeError::of(NODE))? {
            worked = true;
            self.command(&state)?;
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;

    fn state(agents: f64, obstacles: f64) -> SimState {
        let mut state = SimState::new(1, (0, 0, 0.0), &[0.0], (&[0.0], &[0.0])).unwrap();
        state.min_agent_distance = agents;
        state.min_obstacle_distance = obstacles;
        state
    }

    #[test]
    fn without_thresholds_every_state_is_anchored_with_them_only_those_close_to_a_collision() {
        let every = AnchorRule::default();
        assert!(every.at_risk(&state(5.0, 5.0)));
        let close = AnchorRule {
            below: Some((0.05, 0.1)),
        };
        assert!(
            !close.at_risk(&state(0.05, 0.1)),
            "at the thresholds: not under"
        );
        assert!(
            !close.at_risk(&state(1e9, 2.0)),
            "the wire's +∞ and open space"
        );
        assert!(close.at_risk(&state(0.049, 2.0)), "two drones close");
        assert!(
            close.at_risk(&state(2.0, 0.099)),
            "a drone near an obstacle"
        );
        assert!(close.at_risk(&state(-0.01, 0.5)), "a collision");
    }
}
