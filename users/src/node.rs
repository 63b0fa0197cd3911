//! The simulated user on the pipeline: it watches the simulator's states and sends its
//! teacher's answers as [`Feedback`].

use auc_ipc::journal::{self, Journal, StateEntry};
use auc_ipc::link::{CONTROL, Inbox, Link, SIM_STATE, Service, Wakeup};
use auc_ipc::message::{Control, Feedback, RunDomain, SimState};
use auc_ipc::node::{NodeError, PipelineNode, Progress, stop_requested};
use auc_ipc::ports::{Ports, Wakeups};
use auc_ipc::sender::FeedbackSender;

use crate::teacher::{PartialTeacher, TeacherCounts};

/// The node's name in its errors and the run's counts.
const NODE: &str = "user";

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

/// Which PDPs of a state the user judges (its domain says).
pub use auc_domains::Watches;

/// The simulated user's node.
pub struct UserNode<S: Service> {
    teacher: PartialTeacher,
    watches: Watches,
    run_id: u64,
    domain: RunDomain,
    states: Inbox<S, SimState>,
    control: Inbox<S, Control>,
    /// Its feedback, kept until the learner has answered it (sent again to a restarted one).
    feedback: FeedbackSender<S>,
    wakeups: Wakeups<S>,
    episode: Option<u32>,
    /// The measured PDPs as perceived so far this episode.
    perceived: Perception,
    /// The last step of the episode it has watched.
    last_step: Option<u32>,
    /// Where it writes the states it watched.
    journal: Option<Journal>,
    /// A restart's journals (its own, the controller's): the states to watch again before
    /// going on, built once the first live state is in.
    restart: Option<(std::path::PathBuf, std::path::PathBuf)>,
    /// Table 5.2's user: after the first episode, random segments of it instead of the
    /// episode flown.
    segments: Option<Segments>,
    refused: u64,
}

/// What Table 5.2's user is shown after the first episode: random segments of that episode
/// (the initial behaviour), as many as fill an episode's judged time.
#[derive(Debug)]
struct Segments {
    /// A segment's length (s).
    length: f64,
    /// No segment starts before this episode time (s).
    settle: f64,
    rng: rand_chacha::ChaCha8Rng,
    /// The first episode's judged states: time and what the user saw.
    first: Vec<(f64, Vec<f64>)>,
}

impl<S: Service> std::fmt::Debug for UserNode<S> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UserNode")
            .field("run_id", &self.run_id)
            .field("feedback", &self.feedback)
            .finish_non_exhaustive()
    }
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
        let mut ports = Ports::new(link, NODE);
        Ok(Self {
            states: ports.inbox(&SIM_STATE)?,
            control: ports.inbox(&CONTROL)?,
            feedback: ports.feedback_sender(run_id, source)?,
            wakeups: ports.wakeups(),
            teacher,
            watches,
            run_id,
            domain,
            episode: None,
            perceived: Perception::default(),
            last_step: None,
            journal: None,
            restart: None,
            segments: None,
            refused: 0,
        })
    }

    /// Table 5.2's user: it judges the first episode (the initial behaviour) as it is flown,
    /// and after it, instead of each episode flown, random segments of that first one, each
    /// `length` seconds long and starting after `settle`, as many as fill the episode's time
    /// from `settle` on (drawn from `seed` and the episode), shown one after another — its
    /// queries come on the time it has watched, each about the moment it sees. Its feedback
    /// about them is sent, about the episode flown, before that episode's end-of-episode word.
    pub fn judging_segments_of_the_first(
        mut self,
        (length, settle): (f64, f64),
        seed: u64,
    ) -> Self {
        use rand::SeedableRng as _;
        self.segments = Some(Segments {
            length: length.max(1e-6),
            settle: settle.max(0.0),
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            first: Vec::new(),
        });
        self
    }

    /// Table 5.2's user's feedback at the end of episode `episode`: about random segments of
    /// the first episode.
    fn judge_segments(&mut self, episode: u32) -> Result<(), NodeError> {
        use rand::Rng as _;
        let Some(segments) = &mut self.segments else {
            return Ok(());
        };
        let Some(end) = segments.first.last().map(|s| s.0) else {
            return Ok(());
        };
        let (length, settle) = (segments.length, segments.settle);
        let n = ((end - settle) / length).floor().max(1.0) as usize;
        let latest = (end - length).max(settle);
        let mut starts: Vec<f64> = (0..n)
            .map(|_| segments.rng.random_range(0.0..=1.0) * (latest - settle) + settle)
            .collect();
        starts.sort_by(f64::total_cmp);
        let mut shown: Vec<(f64, Vec<f64>)> = Vec::new();
        let mut clocks = Vec::new();
        let mut clock = settle;
        for start in starts {
            let mut previous: Option<f64> = None;
            for (t, seen) in segments
                .first
                .iter()
                .filter(|(t, _)| *t >= start && *t < start + length)
            {
                clock += previous.map_or(0.0, |p| t - p);
                previous = Some(*t);
                shown.push((*t, seen.clone()));
                clocks.push(clock);
            }
            // The next segment is shown a step later.
            clock += segments
                .first
                .get(1)
                .map_or(0.0, |s| s.0 - segments.first[0].0);
        }
        self.teacher.start_episode();
        for ((t, seen), clock) in shown.iter().zip(clocks) {
            if let Some(said) = self.teacher.observe_on(clock, *t, seen) {
                let feedback =
                    Feedback::new(self.run_id, self.feedback.next(), (episode, *t), &said)
                        .map_err(NodeError::of(NODE))?;
                self.send(feedback)?;
            }
        }
        Ok(())
    }

    /// Takes the topics' wake-ups out, for [`auc_ipc::node::run_process`] to sleep on while it
    /// steps the node.
    pub fn take_wakeups(&mut self) -> Vec<Wakeup<S>> {
        self.wakeups.take()
    }

    /// Messages sent so far (feedback and end-of-episode words).
    pub fn sent(&self) -> u64 {
        self.feedback.next().1
    }

    /// The teacher's counts.
    pub fn counts(&self) -> TeacherCounts {
        self.teacher.counts()
    }

    /// Keeps a journal of the states it watches in `path`. Where it exists already, this node
    /// is a restart of one that died: before going on it watches again every state of the run —
    /// its own journal's, and the ones it missed while dead from the controller's journal
    /// `controller` (the controller answers every state but an episode's last, whose place is
    /// known) — sending again everything it says (the learner answers what it holds already
    /// as a duplicate), so its teacher is where the one that died would be now.
    ///
    /// # Errors
    /// A journal that cannot be opened.
    pub fn with_journal(
        mut self,
        path: &std::path::Path,
        controller: &std::path::Path,
    ) -> Result<Self, NodeError> {
        if path.exists() {
            self.restart = Some((path.to_path_buf(), controller.to_path_buf()));
        }
        self.journal = Some(Journal::open(path).map_err(NodeError::of(NODE))?);
        Ok(self)
    }

    fn journal_state(&mut self, state: &SimState) -> Result<(), NodeError> {
        match &mut self.journal {
            Some(journal) => journal
                .append(&StateEntry::of(state, true))
                .map_err(NodeError::of(NODE)),
            None => Ok(()),
        }
    }

    /// The run's states up to the live state `first`, from the journals: by (episode, step),
    /// each episode before the last closed by its done state.
    fn history(&self, first: &SimState) -> Result<Vec<SimState>, NodeError> {
        let Some((own, controller)) = &self.restart else {
            return Ok(Vec::new());
        };
        let read = |path: &std::path::Path| -> Result<Vec<StateEntry>, NodeError> {
            journal::read(path).map_err(NodeError::of(NODE))
        };
        // The controller journals a state before it answers it, and the simulator publishes
        // the next only after the answer: the state before the first live one is there, or soon.
        let wanted = (first.episode, first.step.saturating_sub(1));
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
        let mut answered = read(controller)?;
        while first.step > 0
            && !answered.iter().any(|w| (w.episode, w.step) == wanted)
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(std::time::Duration::from_millis(5));
            answered = read(controller)?;
        }
        let mut all: std::collections::BTreeMap<(u32, u32), StateEntry> =
            std::collections::BTreeMap::new();
        for w in answered.into_iter().chain(read(own)?) {
            let key = (w.episode, w.step);
            // Our own copy says whether it was the episode's last.
            if w.done.is_some() || !all.contains_key(&key) {
                all.insert(key, w);
            }
        }
        let mut out = Vec::new();
        let mut previous: Option<(u32, u32, f64)> = None;
        for ((episode, step), w) in &all {
            if (*episode, *step) >= (first.episode, first.step) {
                break;
            }
            if let Some((e, s, t)) = previous
                && e != *episode
                && let Some(last) = all.get(&(e, s))
                && last.done != Some(true)
            {
                // The episode before ended after step `s`: its done state (only its being the
                // last matters to the user).
                let dt = t / f64::from(s.max(1));
                let done = StateEntry {
                    step: s + 1,
                    time: t + dt,
                    done: Some(true),
                    ..last.clone()
                };
                out.push(done.state(self.run_id).map_err(NodeError::of(NODE))?);
            }
            out.push(w.state(self.run_id).map_err(NodeError::of(NODE))?);
            previous = Some((*episode, *step, w.time));
        }
        Ok(out)
    }

    fn send(&mut self, feedback: Feedback) -> Result<(), NodeError> {
        self.feedback.send(feedback).map_err(NodeError::of(NODE))
    }

    /// Takes in the learner's acknowledgements and, when a learner greets the run (restarted
    /// after its process died), sends again what it has not acknowledged.
    fn follow_learner(&mut self) -> Result<bool, NodeError> {
        self.feedback.follow(|_| {}).map_err(NodeError::of(NODE))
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
        self.journal_state(state)?;
        if state.done == 1 {
            if state.episode > 0 {
                self.judge_segments(state.episode)?;
            }
            let end = Feedback::end_of_episode(self.run_id, self.feedback.next(), state.episode);
            self.send(end)?;
            return Ok(());
        }
        let shown = match self.watches {
            Watches::Applied => state.applied_pdps().to_vec(),
            Watches::Measured => self.perceived.see(state.time, state.measured_pdps()),
        };
        if let Some(segments) = &mut self.segments {
            if state.episode > 0 {
                // Not this episode: segments of the first, at its end.
                return Ok(());
            }
            segments.first.push((state.time, shown.clone()));
        }
        if let Some(said) = self.teacher.observe(state.time, &shown) {
            let feedback = Feedback::new(
                self.run_id,
                self.feedback.next(),
                (state.episode, state.time),
                &said,
            )
            .map_err(NodeError::of(NODE))?;
            self.send(feedback)?;
        }
        Ok(())
    }
}

impl<S: Service> PipelineNode for UserNode<S> {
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
        worked |= self.follow_learner()?;
        while let Some(state) = self.states.receive().map_err(NodeError::of(NODE))? {
            worked = true;
            if self.restart.is_some() {
                for past in self.history(&state)? {
                    self.watch(&past)?;
                }
                self.restart = None;
            }
            self.watch(&state)?;
        }
        Ok(if worked {
            Progress::Worked
        } else {
            Progress::Waiting
        })
    }
}
