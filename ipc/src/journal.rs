//! A node's journal: one JSON line per entry, appended as the node goes, read back by the
//! process that restarts it. A line counts once it is complete: a torn last line (the process
//! died writing it) is left out on reading.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::PdpSpec;
use crate::message::{MessageError, SimState};

/// Why a journal cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("journal {path}: {reason}")]
pub struct JournalError {
    /// The journal's file.
    pub path: String,
    /// What went wrong.
    pub reason: String,
}

/// A journal open for appending.
#[derive(Debug)]
pub struct Journal {
    path: PathBuf,
    file: std::fs::File,
}

impl Journal {
    /// Opens the journal at `path` for appending (its folder and file created if need be).
    ///
    /// # Errors
    /// A folder or file that cannot be made or opened.
    pub fn open(path: &Path) -> Result<Self, JournalError> {
        if let Some(folder) = path.parent() {
            std::fs::create_dir_all(folder).map_err(|e| error(path, &e))?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| error(path, &e))?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends `entry` as one line.
    ///
    /// # Errors
    /// An entry that cannot be serialised, or a failed write.
    pub fn append<T: Serialize>(&mut self, entry: &T) -> Result<(), JournalError> {
        let mut line = serde_json::to_string(entry).map_err(|e| error(&self.path, &e))?;
        line.push('\n');
        self.file
            .write_all(line.as_bytes())
            .map_err(|e| error(&self.path, &e))
    }
}

/// The complete entries of the journal at `path`, in order; none where there is no journal.
///
/// # Errors
/// A journal that exists but cannot be read.
pub fn read<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>, JournalError> {
    let text = match std::fs::read_to_string(path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(error(path, &e)),
    };
    Ok(text
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect())
}

fn error(path: &Path, e: &dyn std::fmt::Display) -> JournalError {
    JournalError {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// One line of the simulator's journal.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub enum SimEntry {
    /// An episode started: episode, seed, the control's sequence number.
    Start(u32, u64, u64),
    /// A command applied: the step it answered, the action, the PDPs applied.
    Step(u32, Vec<f64>, Vec<f64>),
}

/// An episode's states as the PDPs applied: the episode, and each state's time and applied
/// PDPs, in order.
pub type AppliedStates = (u32, Vec<(f64, Vec<f64>)>);

/// The PDPs the plant applied over the last episode of the simulator's journal at `path`: the
/// episode, and each state's time and applied PDPs in order — the first state's the defaults
/// of `specs`, the state after step `k` at `(k + 1) × control_timestep` (the simulator's own
/// arithmetic, so the same times to the bit). The simulator writes a step before it publishes
/// the state it leads to, so every state it has published is here. `None` where no episode has
/// started.
///
/// # Errors
/// A journal that exists but cannot be read.
pub fn applied_in_last_episode(
    path: &Path,
    specs: &[PdpSpec],
    control_timestep: f64,
) -> Result<Option<AppliedStates>, JournalError> {
    let entries: Vec<SimEntry> = read(path)?;
    let Some(((episode, ..), steps)) = SimEntry::last_episode(&entries) else {
        return Ok(None);
    };
    let mut states = vec![(0.0, crate::pdp::defaults(specs))];
    for (step, _, pdps) in steps {
        states.push((f64::from(step + 1) * control_timestep, pdps.to_vec()));
    }
    Ok(Some((episode, states)))
}

/// An episode's start in the simulator's journal: episode, seed, the control's sequence number.
pub type EpisodeStart = (u32, u64, u64);

/// A step in the simulator's journal: the step it answered, the action, the PDPs applied.
pub type StepApplied<'a> = (u32, &'a [f64], &'a [f64]);

impl SimEntry {
    /// The last episode of a simulator's journal `entries`: its start and the steps applied
    /// since, in order; `None` where no episode has started.
    pub fn last_episode(
        entries: &[Self],
    ) -> Option<(EpisodeStart, impl Iterator<Item = StepApplied<'_>>)> {
        let start = entries.iter().rposition(|e| matches!(e, Self::Start(..)))?;
        let Self::Start(episode, seed, sequence) = entries[start] else {
            return None;
        };
        let steps = entries[start + 1..].iter().filter_map(|e| match e {
            Self::Step(step, action, pdps) => Some((*step, action.as_slice(), pdps.as_slice())),
            Self::Start(..) => None,
        });
        Some(((episode, seed, sequence), steps))
    }
}

/// A simulator state as the controller's and the user's journals keep it. The user's says
/// whether the state was its episode's last; the controller's, which never answers that one,
/// says nothing.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct StateEntry {
    /// Episode.
    pub episode: u32,
    /// Step.
    pub step: u32,
    /// Episode time (s).
    pub time: f64,
    /// The observation.
    pub observation: Vec<f64>,
    /// The measured PDPs.
    pub measured: Vec<f64>,
    /// The applied PDPs.
    pub applied: Vec<f64>,
    /// Whether it was the episode's last, where the journal says.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub done: Option<bool>,
}

impl StateEntry {
    /// The entry of `state`, saying whether it was the episode's last or not (`with_done`).
    pub fn of(state: &SimState, with_done: bool) -> Self {
        Self {
            episode: state.episode,
            step: state.step,
            time: state.time,
            observation: state.observation().to_vec(),
            measured: state.measured_pdps().to_vec(),
            applied: state.applied_pdps().to_vec(),
            done: with_done.then_some(state.done == 1),
        }
    }

    /// The state again, of run `run_id` (reward and clearances are not kept).
    ///
    /// # Errors
    /// Vectors past their capacity.
    pub fn state(&self, run_id: u64) -> Result<SimState, MessageError> {
        let mut state = SimState::new(
            run_id,
            (self.episode, self.step, self.time),
            &self.observation,
            (&self.measured, &self.applied),
        )?;
        state.done = u32::from(self.done == Some(true));
        Ok(state)
    }
}
