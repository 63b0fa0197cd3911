//! The simulator node: the environment on the pipeline. The simulator owns time — it publishes
//! the state of step `k` and steps only when the command for step `k` has arrived — so a run is
//! the same in one process and in three.
//!
//! It answers [`Control`] messages (start an episode from a seed, pause, resume, stop) and
//! [`Command`]s; every received message is checked first, and a bad one is counted and never
//! acted on (a refused command gets the same state again, so the controller can answer anew).

use auc_ipc::PdpSpec;
use auc_ipc::journal::{self, Journal, JournalError, SimEntry as Entry};
use auc_ipc::link::{COMMAND, CONTROL, Inbox, Link, Outbox, POSES, SIM_STATE, Service, Wakeup};
use auc_ipc::message::{
    Command, Control, ControlKind, Expect, MAX_GEOMS, MAX_OBSERVATION, MAX_PDPS, MessageError,
    Poses, SimState, fill,
};
use auc_ipc::node::{NodeError, PipelineNode, Progress};
use auc_ipc::ports::{Ports, Wakeups};

use crate::{Env, Step};

/// The node's name in its errors and the run's counts.
const NODE: &str = "sim";

/// What the simulator reports as a clearance before it has measured one.
pub const NO_CLEARANCE: f64 = 1e9;

/// Messages the simulator refused, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Refusals {
    /// Control messages.
    pub control: u64,
    /// Commands that failed their checks or the environment's.
    pub command: u64,
    /// Commands for another step or episode than the one awaited (stale or early).
    pub out_of_step: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// No episode running.
    Idle,
    /// State `step` of `episode` published; waiting for its command.
    Awaiting { episode: u32, step: u32 },
}

/// The simulator node.
pub struct SimNode<S: Service> {
    env: Box<dyn Env>,
    run_id: u64,
    specs: Vec<PdpSpec>,
    duration: f64,
    states: Outbox<S, SimState>,
    /// The moving geoms' poses for viewers, with every state; `None` for a model with more
    /// than a message holds (the run goes on undrawn).
    poses: Option<(Outbox<S, Poses>, crate::scene::Moving)>,
    commands: Inbox<S, Command>,
    control: Inbox<S, Control>,
    wakeups: Wakeups<S>,
    phase: Phase,
    paused: bool,
    /// Simulated seconds per wall-clock second, if paced; and the wall-clock instant that the
    /// episode time `.1` is due at.
    pace: Option<(f64, Option<(std::time::Instant, f64)>)>,
    last: Option<SimState>,
    control_sequence: u64,
    refusals: Refusals,
    /// Where every start and applied command is written, so that a restarted simulator can
    /// replay its episode to the step where the one that died stopped.
    journal: Option<Journal>,
}

impl<S: Service> std::fmt::Debug for SimNode<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimNode")
            .field("domain", &self.env.spec().domain)
            .field("run_id", &self.run_id)
            .field("phase", &self.phase)
            .field("refusals", &self.refusals)
            .finish_non_exhaustive()
    }
}

impl<S: Service> SimNode<S> {
    /// The node for `env` in run `run_id`, its topics opened on `link`.
    ///
    /// # Errors
    /// A topic that cannot be opened.
    pub fn new(env: Box<dyn Env>, run_id: u64, link: &Link<S>) -> Result<Self, NodeError> {
        let spec = env.spec();
        let specs = spec.pdps.clone();
        let duration = spec.duration();
        let mut ports = Ports::new(link, NODE);
        let moving = crate::scene::Moving::of(env.physics().model());
        let poses = if moving.len() <= MAX_GEOMS {
            Some((ports.outbox(&POSES)?, moving))
        } else {
            None
        };
        Ok(Self {
            states: ports.outbox(&SIM_STATE)?,
            poses,
            commands: ports.inbox(&COMMAND)?,
            control: ports.inbox(&CONTROL)?,
            wakeups: ports.wakeups(),
            env,
            run_id,
            specs,
            duration,
            phase: Phase::Idle,
            paused: false,
            pace: None,
            last: None,
            control_sequence: 0,
            refusals: Refusals::default(),
            journal: None,
        })
    }

    /// Runs at `pace` times wall-clock speed (a person can watch at 1), holding each step until
    /// its time; unpaced (as fast as the loop goes) without.
    ///
    /// # Errors
    /// A pace that is not positive and finite.
    pub fn with_pace(mut self, pace: Option<f64>) -> Result<Self, NodeError> {
        if let Some(p) = pace
            && !(p.is_finite() && p > 0.0)
        {
            return Err(NodeError::new(
                NODE,
                format!("--pace {p}: must be a positive finite number"),
            ));
        }
        self.pace = pace.map(|p| (p, None));
        Ok(self)
    }

    /// Keeps a journal in `path`. Where it exists already, this node is a restart of one that
    /// died: it replays the journal's last episode (the same resets and steps, so the same
    /// state to the bit), publishes where that node stood, and goes on from there.
    ///
    /// # Errors
    /// A journal that cannot be read, replayed or written.
    pub fn with_journal(mut self, path: &std::path::Path) -> Result<Self, NodeError> {
        let fail = |e: JournalError| NodeError::new(NODE, e);
        // Complete lines only: a torn last line is a command that was never applied.
        let entries: Vec<Entry> = journal::read(path).map_err(fail)?;
        self.replay(&entries)?;
        self.journal = Some(Journal::open(path).map_err(fail)?);
        Ok(self)
    }

    /// Replays the last episode of `entries`, then publishes its states again (the others take
    /// a state they have seen already as the same one).
    fn replay(&mut self, entries: &[Entry]) -> Result<(), NodeError> {
        let Some(((episode, seed, sequence), steps)) = Entry::last_episode(entries) else {
            return Ok(());
        };
        self.control_sequence = sequence + 1;
        let observation = self
            .env
            .reset(seed)
            .map_err(|e| NodeError::new(NODE, format!("replaying episode {episode}: {e}")))?;
        let applied = auc_ipc::pdp::defaults(&self.specs);
        let mut states = vec![
            self.state((episode, 0), &observation, &applied, None)
                .map_err(NodeError::of(NODE))?,
        ];
        for (step, action, pdps) in steps {
            let outcome = self
                .env
                .step(action)
                .map_err(|e| NodeError::new(NODE, format!("replaying step {step}: {e}")))?;
            states.push(
                self.state(
                    (episode, step + 1),
                    &outcome.observation,
                    pdps,
                    Some(&outcome),
                )
                .map_err(NodeError::of(NODE))?,
            );
        }
        // The whole episode again: what the one that died published last may have gone with
        // its memory before everyone read it; each receiver keeps the first copy of a step.
        for state in states {
            self.publish(state)?;
        }
        let now = self.last.map_or(0.0, |s| s.time);
        self.anchor(now);
        Ok(())
    }

    fn write(&mut self, entry: &Entry) -> Result<(), NodeError> {
        match &mut self.journal {
            Some(journal) => journal.append(entry).map_err(NodeError::of(NODE)),
            None => Ok(()),
        }
    }

    /// Sets the pace's clock: episode time `time` is due now.
    fn anchor(&mut self, time: f64) {
        if let Some((_, anchor)) = &mut self.pace {
            *anchor = Some((std::time::Instant::now(), time));
        }
    }

    /// Waits until episode time `time` is due.
    fn hold_until(&self, time: f64) {
        if let Some((pace, Some((wall, at)))) = self.pace {
            let due = wall + std::time::Duration::from_secs_f64(((time - at) / pace).max(0.0));
            let now = std::time::Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
    }

    /// Takes the topics' wake-ups out, for [`auc_ipc::node::run_process`] to sleep on while it
    /// steps the node.
    pub fn take_wakeups(&mut self) -> Vec<Wakeup<S>> {
        self.wakeups.take()
    }

    /// Messages refused so far.
    pub fn refusals(&self) -> Refusals {
        self.refusals
    }

    fn expect(&self) -> Expect<'_> {
        let spec = self.env.spec();
        Expect {
            run_id: self.run_id,
            pdps: &self.specs,
            observation_dim: spec.observation_dim,
            action_dim: spec.action_dim,
            episode_duration: self.duration,
        }
    }

    fn state(
        &self,
        (episode, step): (u32, u32),
        observation: &[f64],
        applied: &[f64],
        outcome: Option<&Step>,
    ) -> Result<SimState, MessageError> {
        let spec = self.env.spec();
        let (reward, min_agent, min_obstacle, collisions, done) = match outcome {
            Some(s) => (
                s.reward,
                s.safety.min_agent_distance.min(NO_CLEARANCE),
                s.safety.min_obstacle_distance.min(NO_CLEARANCE),
                s.safety.collisions,
                s.done,
            ),
            None => (0.0, NO_CLEARANCE, NO_CLEARANCE, 0, false),
        };
        Ok(SimState {
            run_id: self.run_id,
            episode,
            step,
            time: f64::from(step) * spec.control_timestep,
            observation_len: observation.len() as u32,
            pdp_len: self.specs.len() as u32,
            observation: fill::<MAX_OBSERVATION>("observation", observation)?,
            measured_pdps: fill::<MAX_PDPS>("measured_pdps", &self.env.pdps())?,
            applied_pdps: fill::<MAX_PDPS>("applied_pdps", applied)?,
            reward,
            min_agent_distance: min_agent,
            min_obstacle_distance: min_obstacle,
            collisions,
            done: u32::from(done),
        })
    }

    fn publish(&mut self, state: SimState) -> Result<(), NodeError> {
        self.states.send(state).map_err(NodeError::of(NODE))?;
        if let Some((outbox, moving)) = &self.poses {
            let (position, orientation) = moving.poses(self.env.physics());
            let poses = Poses::new(
                self.run_id,
                (state.episode, state.step, state.time),
                &position,
                &orientation,
            )
            .map_err(|e| NodeError::new(NODE, format!("the geoms' poses: {e}")))?;
            outbox.send(poses).map_err(NodeError::of(NODE))?;
        }
        self.last = Some(state);
        self.phase = if state.done == 1 {
            Phase::Idle
        } else {
            Phase::Awaiting {
                episode: state.episode,
                step: state.step,
            }
        };
        Ok(())
    }

    fn start(&mut self, episode: u32, seed: u64) -> Result<(), NodeError> {
        let observation = self
            .env
            .reset(seed)
            .map_err(|e| NodeError::new(NODE, format!("resetting episode {episode}: {e}")))?;
        let applied = auc_ipc::pdp::defaults(&self.specs);
        let state = self
            .state((episode, 0), &observation, &applied, None)
            .map_err(NodeError::of(NODE))?;
        self.publish(state)
    }

    fn handle_control(&mut self, control: Control) -> Result<Option<Progress>, NodeError> {
        let kind = match control.validate(self.run_id) {
            Ok(kind) if control.sequence >= self.control_sequence => kind,
            // The last control again (a restarted simulator is handed the latest as it joins):
            // already done.
            Ok(_) if control.sequence + 1 == self.control_sequence => return Ok(None),
            _ => {
                self.refusals.control += 1;
                return Ok(None);
            }
        };
        self.control_sequence = control.sequence + 1;
        match kind {
            ControlKind::Start | ControlKind::Reset => {
                self.write(&Entry::Start(
                    control.episode,
                    control.seed,
                    control.sequence,
                ))?;
                self.start(control.episode, control.seed)?;
                self.anchor(0.0);
            }
            ControlKind::Pause => self.paused = true,
            ControlKind::Resume => {
                self.paused = false;
                let now = self.last.map_or(0.0, |s| s.time);
                self.anchor(now);
            }
            ControlKind::Stop => return Ok(Some(Progress::Finished)),
        }
        Ok(None)
    }

    fn handle_command(&mut self, command: Command) -> Result<(), NodeError> {
        // The command for the step just taken, again (a controller answering a restarted
        // simulator's replayed states): already applied.
        if let Some(last) = self.last
            && command.episode == last.episode
            && command.step + 1 == last.step
        {
            return Ok(());
        }
        let Phase::Awaiting { episode, step } = self.phase else {
            self.refusals.out_of_step += 1;
            return Ok(());
        };
        if command.validate(&self.expect()).is_err() {
            self.refusals.command += 1;
            return self.republish();
        }
        if command.episode != episode || command.step != step {
            self.refusals.out_of_step += 1;
            return Ok(());
        }
        self.hold_until(f64::from(step + 1) * self.env.spec().control_timestep);
        match self.env.step(command.action()) {
            Ok(outcome) => {
                self.write(&Entry::Step(
                    step,
                    command.action().to_vec(),
                    command.pdps().to_vec(),
                ))?;
                let state = self
                    .state(
                        (episode, step + 1),
                        &outcome.observation,
                        command.pdps(),
                        Some(&outcome),
                    )
                    .map_err(NodeError::of(NODE))?;
                self.publish(state)
            }
            // An action the plant refuses (a PDP out of range, say): nothing was applied.
            Err(_) => {
                self.refusals.command += 1;
                self.republish()
            }
        }
    }

    fn republish(&mut self) -> Result<(), NodeError> {
        match self.last {
            Some(state) => self.publish(state),
            None => Ok(()),
        }
    }
}

impl<S: Service> PipelineNode for SimNode<S> {
    fn name(&self) -> &str {
        NODE
    }

    fn refused(&self) -> u64 {
        let r = self.refusals;
        r.control + r.command + r.out_of_step
    }

    fn step(&mut self) -> Result<Progress, NodeError> {
        let mut worked = false;
        while let Some(control) = self.control.receive().map_err(NodeError::of(NODE))? {
            worked = true;
            if let Some(progress) = self.handle_control(control)? {
                return Ok(progress);
            }
        }
        if !self.paused
            && let Some(command) = self.commands.receive().map_err(NodeError::of(NODE))?
        {
            worked = true;
            self.handle_command(command)?;
        }
        if worked {
            Ok(Progress::Worked)
        } else {
            // Idle (paused, or between episodes): let subscribers that joined late have the
            // latest state.
            self.states
                .update_connections()
                .map_err(NodeError::of(NODE))?;
            Ok(Progress::Waiting)
        }
    }
}
