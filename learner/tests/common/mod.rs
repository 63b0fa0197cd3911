//! What several of the learner's test files share.

// Each test binary uses a part of this module.
#![allow(dead_code)]

use auc_learner::{PdpSpace, PdpSpec};

/// The episode's length of [`space`] (s).
pub const DURATION: f64 = 10.0;

/// Two PDPs on [0, 2], default 1, over a 10 s episode.
pub fn space() -> PdpSpace {
    PdpSpace {
        axes: vec![
            PdpSpec::bounded("a", (0.0, 2.0), 1.0, ""),
            PdpSpec::bounded("b", (0.0, 2.0), 1.0, ""),
        ],
        episode_duration: DURATION,
    }
}

/// A fresh folder `auc-{name}-{pid}` under the temporary directory.
pub fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("auc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("a scratch folder");
    dir
}
