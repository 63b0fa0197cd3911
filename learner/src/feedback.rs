//! Partial preferences, their conversion into targets, and the durable feedback log.
//!
//! A feedback item is a time `t` and, for each PDP it names, a [`Preference`]: a direction
//! (increase / keep / decrease) or an explicit value. A direction becomes a target relative to
//! the value the run had at `t`: plus or minus the PDP's step (clamped into its range), or that
//! value itself for "keep". The JSON form of an item is
//! `{"t": 3.5, "observed": {"0": "increase", "2": 1.25}}`.
//!
//! The [`FeedbackLog`] is append-only JSON lines; an item counts as received only once its line
//! is written, flushed and synced. Every line keeps the item as given and the targets it was
//! turned into, so the model can be rebuilt from the log alone.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::space::PdpSpace;
use crate::{FeedbackError, LearnerError};

pub use auc_ipc::message::{Direction, Preference};

/// One partial preference: a time and the PDPs it names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FeedbackItem {
    /// When, in seconds from the start of the episode.
    pub t: f64,
    /// The PDPs named, by index.
    pub observed: BTreeMap<usize, Preference>,
}

/// A feedback item turned into targets: what the model is trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The moment it is about (s): the item's time, less the learner's answer delay
    /// ([`crate::Learner::moment_of`]).
    pub t: f64,
    /// Target value of each PDP named, by index.
    pub targets: BTreeMap<usize, f64>,
    /// For each PDP named with a direction, the run's value the direction was said about (what
    /// was applied at `t`): "increase" says the user's target lay above it, "decrease" below,
    /// "keep" near it (the answer likelihood, [`crate::GplvmConfig::answer_likelihood`], uses
    /// exactly that; `targets` holds the stepped pseudo-target). Empty for given values, and in
    /// logs written before it was kept.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub about: BTreeMap<usize, f64>,
}

impl FeedbackItem {
    /// Parses the JSON of an item, naming the field at fault.
    ///
    /// # Errors
    /// [`LearnerError::Parse`] for malformed JSON or fields, [`FeedbackError::UnknownPdp`] for a
    /// key that is not a PDP index of `space`.
    pub fn from_json(text: &str, space: &PdpSpace) -> Result<Self, LearnerError> {
        let value: Value = auc_ipc::json::from_str(text)
            .map_err(|e| LearnerError::Parse(format!("invalid JSON: {e}")))?;
        Self::from_value(&value, space)
    }

    fn from_value(value: &Value, space: &PdpSpace) -> Result<Self, LearnerError> {
        let object = value
            .as_object()
            .ok_or_else(|| LearnerError::Parse("not a JSON object".into()))?;
        for key in object.keys() {
            if ![
                "t", "observed", "seq", "targets", "about", "about_t", "from",
            ]
            .contains(&key.as_str())
            {
                return Err(LearnerError::Parse(format!("unknown field \"{key}\"")));
            }
        }
        let t = object
            .get("t")
            .ok_or_else(|| LearnerError::Parse("missing field \"t\"".into()))?
            .as_f64()
            .ok_or_else(|| LearnerError::Parse("\"t\" is not a number".into()))?;
        let observed = object
            .get("observed")
            .ok_or_else(|| LearnerError::Parse("missing field \"observed\"".into()))?
            .as_object()
            .ok_or_else(|| LearnerError::Parse("\"observed\" is not an object".into()))?;
        let mut out = BTreeMap::new();
        for (key, v) in observed {
            let index = parse_index(key, space)?;
            let preference = match v {
                Value::Number(n) => Preference::Value(n.as_f64().ok_or_else(|| {
                    LearnerError::Parse(format!("observed[\"{key}\"] is not a number"))
                })?),
                Value::String(s) => Preference::Direction(match s.as_str() {
                    "increase" => Direction::Increase,
                    "keep" => Direction::Keep,
                    "decrease" => Direction::Decrease,
                    other => {
                        return Err(LearnerError::Parse(format!(
                            "observed[\"{key}\"] is \"{other}\"; a direction is \"increase\", \"keep\" or \"decrease\""
                        )));
                    }
                }),
                _ => {
                    return Err(LearnerError::Parse(format!(
                        "observed[\"{key}\"] must be a number or a direction"
                    )));
                }
            };
            out.insert(index, preference);
        }
        Ok(Self { t, observed: out })
    }

    /// Checks the item against `space`: a finite time inside the episode, at least one PDP, and
    /// finite explicit values inside their ranges.
    ///
    /// # Errors
    /// The first [`FeedbackError`] found.
    pub fn validate(&self, space: &PdpSpace) -> Result<(), FeedbackError> {
        if !self.t.is_finite() {
            return Err(FeedbackError::NotFinite {
                field: "t".into(),
                value: self.t,
            });
        }
        if self.t < 0.0 || self.t > space.episode_duration {
            return Err(FeedbackError::TimeOutsideEpisode {
                t: self.t,
                duration: space.episode_duration,
            });
        }
        if self.observed.is_empty() {
            return Err(FeedbackError::Empty);
        }
        for (&index, preference) in &self.observed {
            let Some(axis) = space.axes.get(index) else {
                return Err(FeedbackError::UnknownPdp {
                    key: index.to_string(),
                    last: space.dims().saturating_sub(1),
                });
            };
            if let Preference::Value(value) = *preference {
                check_value(index, value, space)?;
                debug_assert!(axis.low <= value && value <= axis.high);
            }
        }
        Ok(())
    }

    /// Validates the item and turns it into targets. `run_at_t` is the run's PDP vector at the
    /// item's time, needed only for directions.
    ///
    /// # Errors
    /// Any [`FeedbackError`] of [`Self::validate`]; [`FeedbackError::NoRunState`] for a direction
    /// without `run_at_t`; [`FeedbackError::NotFinite`] if the run's value is not finite.
    pub fn resolve(
        &self,
        space: &PdpSpace,
        run_at_t: Option<&[f64]>,
    ) -> Result<Sample, FeedbackError> {
        self.resolve_stepped(space, run_at_t, &|index| space.axes[index].step)
    }

    /// [`Self::resolve`] with the step of a direction on PDP `index` given by `step(index)`.
    ///
    /// # Errors
    /// As [`Self::resolve`].
    pub fn resolve_stepped(
        &self,
        space: &PdpSpace,
        run_at_t: Option<&[f64]>,
        step: &dyn Fn(usize) -> f64,
    ) -> Result<Sample, FeedbackError> {
        self.validate(space)?;
        let mut targets = BTreeMap::new();
        let mut about = BTreeMap::new();
        for (&index, preference) in &self.observed {
            let axis = &space.axes[index];
            let target = match *preference {
                Preference::Value(value) => value,
                Preference::Direction(direction) => {
                    let current = run_at_t
                        .and_then(|run| run.get(index).copied())
                        .ok_or(FeedbackError::NoRunState { index, t: self.t })?;
                    if !current.is_finite() {
                        return Err(FeedbackError::NotFinite {
                            field: format!("the run's PDP {index} at t = {}", self.t),
                            value: current,
                        });
                    }
                    let moved = match direction {
                        Direction::Increase => current + step(index),
                        Direction::Keep => current,
                        Direction::Decrease => current - step(index),
                    };
                    about.insert(index, current);
                    moved.clamp(axis.low, axis.high)
                }
            };
            targets.insert(index, target);
        }
        Ok(Sample {
            t: self.t,
            targets,
            about,
        })
    }
}

fn parse_index(key: &str, space: &PdpSpace) -> Result<usize, FeedbackError> {
    key.parse::<usize>()
        .ok()
        .filter(|&i| i < space.dims())
        .ok_or_else(|| FeedbackError::UnknownPdp {
            key: key.into(),
            last: space.dims().saturating_sub(1),
        })
}

fn check_value(index: usize, value: f64, space: &PdpSpace) -> Result<(), FeedbackError> {
    let axis = &space.axes[index];
    if !value.is_finite() {
        return Err(FeedbackError::NotFinite {
            field: format!("observed[\"{index}\"]"),
            value,
        });
    }
    if value < axis.low || value > axis.high {
        return Err(FeedbackError::OutOfRange {
            index,
            name: axis.name.clone(),
            value,
            low: axis.low,
            high: axis.high,
        });
    }
    Ok(())
}

impl Sample {
    /// A sample of given target values (no directions).
    pub fn new(t: f64, targets: BTreeMap<usize, f64>) -> Self {
        Self {
            t,
            targets,
            about: BTreeMap::new(),
        }
    }

    /// Checks a sample (as read back from a log) against `space`.
    ///
    /// # Errors
    /// The first [`FeedbackError`] found.
    pub fn validate(&self, space: &PdpSpace) -> Result<(), FeedbackError> {
        for (&index, &value) in &self.about {
            if !value.is_finite() {
                return Err(FeedbackError::NotFinite {
                    field: format!("about[\"{index}\"]"),
                    value,
                });
            }
        }
        let as_item = FeedbackItem {
            t: self.t,
            observed: self
                .targets
                .iter()
                .map(|(&i, &v)| (i, Preference::Value(v)))
                .collect(),
        };
        as_item.validate(space)
    }
}

/// Reads a file of feedback items with explicit values, one JSON object per line (blank lines
/// skipped), into samples.
///
/// # Errors
/// [`LearnerError::Io`] if the file cannot be read; [`LearnerError::FeedbackLine`] naming the
/// line and the field at fault otherwise. Either way no sample is returned.
pub fn read_samples(path: &Path, space: &PdpSpace) -> Result<Vec<Sample>, LearnerError> {
    let text = std::fs::read_to_string(path).map_err(|e| LearnerError::io("reading", path, e))?;
    let mut samples = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let sample = FeedbackItem::from_json(line, space)
            .and_then(|item| Ok(item.resolve(space, None)?))
            .map_err(|reason| LearnerError::FeedbackLine {
                path: path.into(),
                line: i + 1,
                reason: Box::new(reason),
            })?;
        samples.push(sample);
    }
    Ok(samples)
}

/// One line of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogRecord {
    /// Position in the log, from 0.
    pub seq: u64,
    /// The item as given.
    pub item: FeedbackItem,
    /// What it was turned into.
    pub sample: Sample,
    /// The message it came in, when it came over the pipeline: a restarted learner knows from
    /// the log which messages it has already taken in, and what they were about.
    pub from: Option<Origin>,
}

/// The pipeline message a logged item came in (written `"from": [source, sequence, episode]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "(u64, u64, u32)", into = "(u64, u64, u32)")]
pub struct Origin {
    /// The sender.
    pub source: u64,
    /// Its sequence number.
    pub sequence: u64,
    /// The episode it was about.
    pub episode: u32,
}

impl From<(u64, u64, u32)> for Origin {
    fn from((source, sequence, episode): (u64, u64, u32)) -> Self {
        Self {
            source,
            sequence,
            episode,
        }
    }
}

impl From<Origin> for (u64, u64, u32) {
    fn from(o: Origin) -> Self {
        (o.source, o.sequence, o.episode)
    }
}

#[derive(Serialize)]
struct LogLine<'a> {
    seq: u64,
    t: f64,
    observed: &'a BTreeMap<usize, Preference>,
    targets: &'a BTreeMap<usize, f64>,
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    about: &'a BTreeMap<usize, f64>,
    /// The moment the item is about, where it is not `t` (an answer delay).
    #[serde(skip_serializing_if = "Option::is_none")]
    about_t: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    from: Option<Origin>,
}

/// The append-only, synced feedback log.
#[derive(Debug)]
pub struct FeedbackLog {
    path: PathBuf,
    file: File,
    records: Vec<LogRecord>,
}

impl FeedbackLog {
    /// Opens (or creates) the log at `path` and reads back every record in it.
    ///
    /// A last line without its newline is an append that never completed (its item was never
    /// acknowledged); it is cut off. Any other bad line is an error naming it.
    ///
    /// # Errors
    /// [`LearnerError::Io`], or [`LearnerError::FeedbackLine`] for a line that is not a valid
    /// record of `space`.
    pub fn open(path: &Path, space: &PdpSpace) -> Result<Self, LearnerError> {
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(LearnerError::io("reading", path, e)),
        };
        let complete = match text.rfind('\n') {
            Some(end) => end + 1,
            None => 0,
        };
        let mut records = Vec::new();
        for (i, line) in text[..complete].lines().enumerate() {
            let record = parse_record(line, space, records.len() as u64).map_err(|reason| {
                LearnerError::FeedbackLine {
                    path: path.into(),
                    line: i + 1,
                    reason: Box::new(reason),
                }
            })?;
            records.push(record);
        }
        let file = OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| LearnerError::io("opening", path, e))?;
        if complete < text.len() {
            file.set_len(complete as u64)
                .map_err(|e| LearnerError::io("truncating an incomplete line of", path, e))?;
        }
        Ok(Self {
            path: path.into(),
            file,
            records,
        })
    }

    /// Appends a validated item and the sample it was turned into. Returns once the line is on
    /// disk (written, flushed and synced); only then does the record join [`Self::records`].
    ///
    /// # Errors
    /// [`LearnerError::Io`]; the record is then not part of the log.
    pub fn append(
        &mut self,
        item: FeedbackItem,
        sample: Sample,
    ) -> Result<&LogRecord, LearnerError> {
        self.append_from(item, sample, None)
    }

    /// [`Self::append`] for the item of message `from` (`(source, sequence)`).
    ///
    /// # Errors
    /// As [`Self::append`].
    pub fn append_from(
        &mut self,
        item: FeedbackItem,
        sample: Sample,
        from: Option<Origin>,
    ) -> Result<&LogRecord, LearnerError> {
        let seq = self.records.len() as u64;
        let line = LogLine {
            seq,
            t: item.t,
            observed: &item.observed,
            targets: &sample.targets,
            about: &sample.about,
            about_t: (sample.t.to_bits() != item.t.to_bits()).then_some(sample.t),
            from,
        };
        let mut text = serde_json::to_string(&line)
            .map_err(|e| LearnerError::Parse(format!("cannot serialise record: {e}")))?;
        text.push('\n');
        self.file
            .write_all(text.as_bytes())
            .and_then(|()| self.file.flush())
            .and_then(|()| self.file.sync_data())
            .map_err(|e| LearnerError::io("appending to", &self.path, e))?;
        self.records.push(LogRecord {
            seq,
            item,
            sample,
            from,
        });
        Ok(self.records.last().expect("just pushed"))
    }

    /// Every record, in order.
    pub fn records(&self) -> &[LogRecord] {
        &self.records
    }

    /// The samples of every record, in order.
    pub fn samples(&self) -> Vec<Sample> {
        self.records.iter().map(|r| r.sample.clone()).collect()
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

fn parse_record(
    line: &str,
    space: &PdpSpace,
    expected_seq: u64,
) -> Result<LogRecord, LearnerError> {
    let value: Value = auc_ipc::json::from_str(line)
        .map_err(|e| LearnerError::Parse(format!("invalid JSON: {e}")))?;
    let seq = value.get("seq").and_then(Value::as_u64);
    if seq != Some(expected_seq) {
        return Err(LearnerError::Parse(format!(
            "\"seq\" is {seq:?}, expected {expected_seq}"
        )));
    }
    let item = FeedbackItem::from_value(&value, space)?;
    item.validate(space)?;
    let targets = value
        .get("targets")
        .and_then(Value::as_object)
        .ok_or_else(|| LearnerError::Parse("missing object \"targets\"".into()))?;
    let mut sample = Sample::new(item.t, BTreeMap::new());
    for (key, v) in targets {
        let index = parse_index(key, space)?;
        let value = v
            .as_f64()
            .ok_or_else(|| LearnerError::Parse(format!("targets[\"{key}\"] is not a number")))?;
        sample.targets.insert(index, value);
    }
    if sample.targets.keys().ne(item.observed.keys()) {
        return Err(LearnerError::Parse(
            "\"targets\" and \"observed\" name different PDPs".into(),
        ));
    }
    if let Some(about) = value.get("about") {
        let about = about
            .as_object()
            .ok_or_else(|| LearnerError::Parse("\"about\" is not an object".into()))?;
        for (key, v) in about {
            let index = parse_index(key, space)?;
            let directed = matches!(item.observed.get(&index), Some(Preference::Direction(_)));
            if !directed {
                return Err(LearnerError::Parse(format!(
                    "about[\"{key}\"]: PDP {index} was not named with a direction"
                )));
            }
            let value = v
                .as_f64()
                .ok_or_else(|| LearnerError::Parse(format!("about[\"{key}\"] is not a number")))?;
            sample.about.insert(index, value);
        }
    }
    if let Some(moment) = value.get("about_t") {
        sample.t = moment
            .as_f64()
            .filter(|m| *m <= item.t)
            .ok_or_else(|| LearnerError::Parse("\"about_t\" is not a number up to \"t\"".into()))?;
    }
    sample.validate(space)?;
    let from = match value.get("from") {
        None => None,
        Some(v) => Some(serde_json::from_value::<Origin>(v.clone()).map_err(|_| {
            LearnerError::Parse("\"from\" is not [source, sequence, episode]".into())
        })?),
    };
    Ok(LogRecord {
        seq: expected_seq,
        item,
        sample,
        from,
    })
}
