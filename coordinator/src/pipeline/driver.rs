//! The coordinator's episode driver: it waits for every node's greeting (between processes), starts
//! each episode once the reference fitted to the last one is in, records each episode with
//! `auc_eval`, and stops the run after the last.

#[allow(unused_imports)]
use super::*;

/// Whether a run has done what it is for, given its episodes so far ([`EpisodeDriver::until`]).
type DoneRule<'a> = Box<dyn FnMut(&[EpisodeResult]) -> bool + 'a>;

/// Where whoever watches the node processes reports one that ended: what happened, and whether
/// it was interrupted (a signal) rather than failed.
pub type Failure = std::sync::Arc<std::sync::Mutex<Option<(String, bool)>>>;

/// The coordinator's part of the run: waits for every node's greeting (between processes),
/// starts each episode once the reference fitted to the last one is in, accumulates the
/// figures, stops the run after the last episode.
pub struct EpisodeDriver<'a, S: Service> {
    /// Where each finished episode's line is written as it finishes.
    live: Option<&'a mut dyn std::io::Write>,
    hellos: Inbox<S, Hello>,
    /// Roles still to greet before the first episode.
    awaiting: Vec<Role>,
    /// Set by whoever watches the node processes: a message when one of them failed.
    failure: Failure,
    control: Outbox<S, Control>,
    states: Inbox<S, SimState>,
    tallies: Inbox<S, Tally>,
    /// Per episode, the items the learner's latest tally of it says it took in.
    tallied: std::collections::BTreeMap<u32, u64>,
    references: Inbox<S, Reference>,
    judge: Judge,
    domain: &'static str,
    episodes: u32,
    seed: u64,
    sequence: u64,
    started: bool,
    pending: Option<u32>,
    latest: Option<Reference>,
    flown_with: u64,
    await_references: bool,
    requests: Inbox<S, Request>,
    refused_requests: u64,
    /// The reference the episode under way is flown with.
    flying: Option<Reference>,
    /// The last finished episode: the reference it flew with and, per state, time, applied
    /// and measured PDPs.
    last_episode: Option<(Reference, Vec<Shown>)>,
    /// The last state taken in: episode and step.
    seen: Option<(u32, u32)>,
    /// The episode under way.
    current: Option<EpisodeRecord>,
    results: Vec<EpisodeResult>,
    /// Asked after each finished episode whether the run has done what it is for (an
    /// evaluation's run that reached its target): then it stops before its last episode.
    done: Option<DoneRule<'a>>,
}

impl<'a, S: Service> EpisodeDriver<'a, S> {
    /// Whether each episode waits for the reference fitted to the last (a simulated user's
    /// end-of-episode word makes the learner publish it); without a simulated user the next
    /// episode starts at once with the latest reference.
    pub fn awaiting_references(mut self, wait: bool) -> Self {
        self.await_references = wait;
        self
    }

    /// Stops the run after the first finished episode for which `done` says so (given every
    /// episode so far, feedback tallied), or after its last.
    pub fn until(mut self, done: impl FnMut(&[EpisodeResult]) -> bool + 'a) -> Self {
        self.done = Some(Box::new(done));
        self
    }

    /// Tells every node to stop (the run is being ended early).
    ///
    /// # Errors
    /// A failed send.
    pub fn stop(&mut self) -> Result<(), NodeError> {
        let episode = self.episode_now();
        self.send(ControlKind::Stop, episode)
    }

    fn episode_now(&self) -> u32 {
        self.current.as_ref().map_or(0, |c| c.result().episode)
    }

    fn send(&mut self, kind: ControlKind, episode: u32) -> Result<(), NodeError> {
        let seed = self
            .seed
            .wrapping_mul(1000)
            .wrapping_add(u64::from(episode))
            % (1 << 32);
        let control = Control::new(RUN_ID, self.sequence, kind, episode, seed);
        self.sequence += 1;
        self.control
            .send(control)
            .map(|_| ())
            .map_err(|e| NodeError::new("coordinator", e))
    }

    fn start(&mut self, episode: u32) -> Result<(), NodeError> {
        self.flown_with = self.latest.map_or(0, |r| r.version);
        self.flying = self.latest;
        self.current = Some(EpisodeRecord::new(episode, self.flown_with));
        self.send(ControlKind::Start, episode)
    }

    fn watch(&mut self, s: &SimState) {
        let Some(current) = &mut self.current else {
            return;
        };
        if s.episode != current.result().episode {
            return;
        }
        // A state seen already (a restarted simulator publishes its episode again).
        if self
            .seen
            .is_some_and(|(e, step)| e == s.episode && s.step <= step)
        {
            return;
        }
        self.seen = Some((s.episode, s.step));
        current.see(s, &self.judge);
        if s.done == 1 {
            if let Some(reference) = self.flying {
                self.last_episode = Some((reference, current.take_shown()));
            }
            self.pending = Some(s.episode + 1);
        }
    }
}

impl<S: Service> PipelineNode for EpisodeDriver<'_, S> {
    fn name(&self) -> &str {
        "coordinator"
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let fail = |e| NodeError::new("coordinator", e);
        if let Some((message, interrupted)) = self.failure.lock().ok().and_then(|f| f.clone()) {
            return Err(if interrupted {
                NodeError::interrupted("coordinator", &message)
            } else {
                NodeError::new("coordinator", message)
            });
        }
        while let Some(hello) = self.hellos.receive().map_err(fail)? {
            match hello.validate(RUN_ID) {
                Ok(role) => self.awaiting.retain(|r| *r != role),
                Err(e) => {
                    return Err(NodeError::new(
                        "coordinator",
                        format!("a node's greeting: {e}"),
                    ));
                }
            }
        }
        if !self.awaiting.is_empty() {
            return Ok(Progress::Waiting);
        }
        if !self.started {
            self.started = true;
            // The learner's first reference (before any feedback) flies episode 0.
            self.pending = Some(0);
        }
        let mut worked = false;
        while let Some(r) = self.references.receive().map_err(fail)? {
            worked = true;
            self.latest = Some(r);
        }
        // The feedback an episode counts is what the learner took in about it: its tally, sent
        // once it has seen the episode's last state and every message that arrived before.
        while let Some(t) = self.tallies.receive().map_err(fail)? {
            worked = true;
            match t.validate(RUN_ID) {
                Ok(()) => {
                    self.tallied.insert(t.episode, t.accepted);
                }
                Err(e) => {
                    return Err(NodeError::new(
                        "coordinator",
                        format!("the learner's tally: {e}"),
                    ));
                }
            }
        }
        while let Some(s) = self.states.receive().map_err(fail)? {
            worked = true;
            self.watch(&s);
        }
        while let Some(r) = self.requests.receive().map_err(fail)? {
            worked = true;
            match r.validate(RUN_ID) {
                Ok(RequestKind::Pause) => self.send(ControlKind::Pause, self.episode_now())?,
                Ok(RequestKind::Resume) => self.send(ControlKind::Resume, self.episode_now())?,
                Err(_) => self.refused_requests += 1,
            }
        }
        let latest = self.latest.map_or(0, |r| r.version);
        // The episode under way closes once the learner has tallied it.
        let tallied = self
            .current
            .as_ref()
            .is_none_or(|c| self.tallied.contains_key(&c.result().episode));
        if let Some(next) = self.pending
            && (latest > u64::from(next) || !self.await_references)
            && tallied
        {
            self.pending = None;
            worked = true;
            if let Some(record) = self.current.take() {
                let mut done = record.into_result();
                done.feedback = self.tallied[&done.episode];
                let line = format!(
                    "episode {}: {} steps, {} feedback, PDP error {:.4}, return {:.3}",
                    done.episode, done.steps, done.feedback, done.pdp_error, done.episode_return
                );
                if let Some(w) = &mut self.live {
                    writeln!(w, "{line}")
                        .and_then(|()| w.flush())
                        .map_err(|e| NodeError::new("coordinator", e))?;
                }
                self.results.push(done);
            }
            let finished = match &mut self.done {
                Some(done) => done(&self.results),
                None => false,
            };
            if next < self.episodes && !finished {
                self.start(next)?;
            } else {
                self.send(ControlKind::Stop, next)?;
                return Ok(Progress::Finished);
            }
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}

/// The coordinator's driver for `episodes` episodes, first waiting for the greetings of
/// `awaiting` (none in one process), writing each finished episode's line to `live`.
///
/// # Errors
/// A topic that cannot be opened.
pub fn driver<'a, S: Service>(
    setup: &Setup,
    episodes: u32,
    awaiting: Vec<Role>,
    link: &Link<S>,
    live: Option<&'a mut dyn std::io::Write>,
) -> anyhow::Result<EpisodeDriver<'a, S>> {
    Ok(EpisodeDriver {
        live,
        hellos: link.inbox(&HELLO)?,
        awaiting,
        failure: std::sync::Arc::default(),
        control: link.outbox(&CONTROL)?,
        states: link.inbox(&SIM_STATE)?,
        tallies: link.inbox(&TALLY)?,
        tallied: std::collections::BTreeMap::new(),
        references: link.inbox(&REFERENCE)?,
        judge: Judge {
            user: setup.target.clone(),
            watches: setup.watches,
            settle: setup.settle,
        },
        domain: setup.domain.name(),
        episodes,
        seed: setup.seed,
        sequence: 0,
        started: false,
        pending: None,
        latest: None,
        flown_with: 0,
        await_references: true,
        requests: link.inbox(&REQUEST)?,
        refused_requests: 0,
        flying: None,
        last_episode: None,
        seen: None,
        current: None,
        results: Vec::new(),
        done: None,
    })
}

impl<S: Service> EpisodeDriver<'_, S> {
    /// Where the process watcher reports a failed node.
    pub fn failure(&self) -> Failure {
        self.failure.clone()
    }

    /// The results of the finished run, and its last reference: the feedback counts are the
    /// learner's final `tally`, the other refusals the nodes' own.
    ///
    /// # Errors
    /// A run that published no reference.
    pub fn finish(
        &self,
        tally: &FeedbackTally,
        nodes: &Refused,
    ) -> anyhow::Result<(RunResults, serde_json::Value)> {
        let reference = self
            .latest
            .ok_or_else(|| anyhow::anyhow!("no reference was published"))?;
        let knots: Vec<(Vec<f64>, Vec<f64>)> = (0..reference.knot_len as usize)
            .map(|k| {
                let (m, v) = reference.knot(k);
                (m.to_vec(), v.to_vec())
            })
            .collect();
        let final_reference = serde_json::json!({
            "version": reference.version,
            "times": reference.times(),
            "mean": knots.iter().map(|k| k.0.clone()).collect::<Vec<_>>(),
            "var": knots.iter().map(|k| k.1.clone()).collect::<Vec<_>>(),
        });
        let mut episodes = self.results.clone();
        for e in &mut episodes {
            e.feedback = tally.accepted_in(e.episode);
        }
        let results = RunResults {
            domain: self.domain.into(),
            seed: self.seed,
            episodes,
            feedback_total: tally.accepted_total(),
            feedback_by_source: tally.accepted_by_source(),
            final_pdp_error: self.results.last().map_or(f64::NAN, |e| e.pdp_error),
            refused: Refusals {
                malformed: tally.refused.malformed,
                unusable: tally.refused.unusable,
                rate_limited: tally.refused.rate_limited,
                learner_states: tally.refused_states,
                simulator: nodes.by("sim"),
                controller: nodes.by("controller"),
                user: nodes.by("user"),
                requests: self.refused_requests,
            },
        };
        Ok((results, final_reference))
    }
}

impl<S: Service> EpisodeDriver<'_, S> {
    /// Writes `report.md` into `dir` ([`auc_eval::report::write_report`]).
    ///
    /// # Errors
    /// A file that cannot be written.
    pub fn write_report(&self, dir: &Path, results: &RunResults) -> anyhow::Result<()> {
        let last = self.last_episode.as_ref().map(|(r, shown)| (r, &shown[..]));
        auc_eval::report::write_report(dir, results, &self.judge.user, last)
    }
}
