//! A learner that does not learn, for the evaluation's calibration: in the learner's place, it
//! hands the controller one fixed reference (no uncertainty) and tallies no feedback. With the
//! user's target itself as that reference it is the *oracle*: a run shows what tracking alone
//! can reach, the floor under every method's PDP error (the evaluation issue's `floor_d`); with
//! every PDP at its default, the behaviour every method starts from.

use auc_ipc::link::{CONTROL, Inbox, Link, Outbox, REFERENCE, SIM_STATE, Service, TALLY};
use auc_ipc::message::{Control, MAX_KNOTS, MAX_PDPS, Reference, RunDomain, SimState, Tally, fill};
use auc_ipc::node::{NodeError, PipelineNode, Progress, stop_requested};
use auc_ipc::ports::Ports;
use auc_users::TargetTrajectory;

const NODE: &str = "learner";

/// The oracle learner node.
pub struct OracleNode<S: Service> {
    reference: Reference,
    references: Outbox<S, Reference>,
    states: Inbox<S, SimState>,
    control: Inbox<S, Control>,
    tallies: Outbox<S, Tally>,
    run_id: u64,
    /// The last episode whose end it has tallied.
    ended: Option<u32>,
    refused: u64,
}

impl<S: Service> OracleNode<S> {
    /// The oracle of `target` on `domain` in run `run_id`, its reference of `knots` knots (at
    /// most [`MAX_KNOTS`]); publishes it at once.
    ///
    /// # Errors
    /// A topic that cannot be opened, a target of other PDPs than the domain's.
    pub fn new(
        target: &TargetTrajectory,
        (run_id, domain): (u64, &RunDomain),
        knots: usize,
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        Self::fixed(&|t| target.at(t), (run_id, domain), knots, link)
    }

    /// The node whose reference is `at(t)` at every knot time `t` (clamped into the domain's
    /// ranges); publishes it at once.
    ///
    /// # Errors
    /// A topic that cannot be opened, values of other PDPs than the domain's.
    pub fn fixed(
        at: &dyn Fn(f64) -> Vec<f64>,
        (run_id, domain): (u64, &RunDomain),
        knots: usize,
        link: &Link<S>,
    ) -> Result<Self, NodeError> {
        let width = at(0.0).len();
        if width != domain.specs.len() || width > MAX_PDPS {
            return Err(NodeError::new(
                NODE,
                format!(
                    "a reference of {width} PDPs for a domain of {}",
                    domain.specs.len()
                ),
            ));
        }
        let knots = knots.clamp(2, MAX_KNOTS);
        let times = auc_learner::node::knot_times(domain.duration, knots);
        let mut mean = [[0.0; MAX_PDPS]; MAX_KNOTS];
        for (k, &t) in times.iter().enumerate() {
            for (i, (v, spec)) in at(t).into_iter().zip(&domain.specs).enumerate() {
                mean[k][i] = v.clamp(spec.low, spec.high);
            }
        }
        let reference = Reference {
            run_id,
            version: 1,
            knot_len: knots as u32,
            pdp_len: domain.specs.len() as u32,
            times: fill::<MAX_KNOTS>("times", &times).map_err(NodeError::of(NODE))?,
            mean,
            var: [[0.0; MAX_PDPS]; MAX_KNOTS],
        };
        reference
            .validate(&domain.expect(run_id))
            .map_err(|e| NodeError::new(NODE, format!("the oracle's reference: {e}")))?;
        let mut ports = Ports::new(link, NODE);
        let node = Self {
            reference,
            references: ports.outbox(&REFERENCE)?,
            states: ports.inbox(&SIM_STATE)?,
            control: ports.inbox(&CONTROL)?,
            tallies: ports.outbox(&TALLY)?,
            run_id,
            ended: None,
            refused: 0,
        };
        node.references
            .send(node.reference)
            .map_err(NodeError::of(NODE))?;
        Ok(node)
    }
}

impl<S: Service> PipelineNode for OracleNode<S> {
    fn name(&self) -> &str {
        NODE
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let (mut worked, stop) =
            stop_requested(&self.control, self.run_id).map_err(NodeError::of(NODE))?;
        while let Some(s) = self.states.receive().map_err(NodeError::of(NODE))? {
            worked = true;
            if s.run_id != self.run_id {
                self.refused += 1;
                continue;
            }
            if s.done != 1 || self.ended.is_some_and(|e| s.episode <= e) {
                continue;
            }
            self.ended = Some(s.episode);
            // No feedback about the episode; the same reference again, as the next version (the
            // coordinator starts an episode on a reference newer than the last).
            let tally = Tally {
                run_id: self.run_id,
                accepted: 0,
                items: 0,
                episode: s.episode,
                reserved: 0,
            };
            self.tallies.send(tally).map_err(NodeError::of(NODE))?;
            self.reference.version += 1;
            self.references
                .send(self.reference)
                .map_err(NodeError::of(NODE))?;
        }
        Ok(if stop {
            Progress::Finished
        } else if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }

    fn refused(&self) -> u64 {
        self.refused
    }
}
