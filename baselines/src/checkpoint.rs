//! Checkpoints of a PbRL run: saved at episode boundaries, checked when loaded, so a run
//! resumed from one continues exactly as the uninterrupted run would.

use std::path::Path;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::BaselineError;

/// A generator's seed and position.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RngState {
    seed: [u8; 32],
    /// The word position, in decimal (a `u128` does not fit JSON's numbers).
    word_pos: String,
}

impl RngState {
    /// The state of `rng`.
    pub fn of(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// The generator at this state.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] for a position that is not a number.
    pub fn restore(&self) -> Result<ChaCha8Rng, BaselineError> {
        let pos: u128 = self.word_pos.parse().map_err(|e| {
            auc_ipc::SettingError::new(
                "rng.word_pos",
                format!("{:?}", self.word_pos),
                format!("{e}"),
            )
        })?;
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// Writes `value` as JSON to `path`, whole or not at all (a temporary file renamed into place).
///
/// # Errors
/// [`BaselineError::Io`] naming the file.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), BaselineError> {
    let text = serde_json::to_string_pretty(value).map_err(|e| BaselineError::bad_file(path, e))?;
    // Whole or not at all: a temporary file beside it, renamed into place.
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, text + "\n").map_err(|e| io(&tmp, &e))?;
    std::fs::rename(&tmp, path).map_err(|e| io(path, &e))
}

/// Reads JSON from `path`.
///
/// # Errors
/// [`BaselineError::Io`] for a file that cannot be read, [`BaselineError::BadFile`] for one that
/// does not parse.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, BaselineError> {
    let text = std::fs::read_to_string(path).map_err(|e| io(path, &e))?;
    serde_json::from_str(&text).map_err(|e| BaselineError::bad_file(path, e))
}

/// An I/O failure naming the path.
pub fn io(path: &Path, error: &std::io::Error) -> BaselineError {
    BaselineError::Io {
        action: "using",
        path: path.to_path_buf(),
        message: error.to_string(),
    }
}
