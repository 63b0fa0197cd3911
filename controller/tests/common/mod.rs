//! What the controller's file tests share: a scratch folder and a small saved agent.

// Each test binary uses a part of this module.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use auc_controller::sac::{Sac, SacConfig};

/// A folder of its own per test, removed afterwards.
pub struct Scratch(pub PathBuf);

impl Scratch {
    /// A fresh folder for `name`.
    pub fn new(name: &str) -> Self {
        static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("auc-files-{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        Self(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Small settings: one hidden layer of 8, a buffer of 50.
pub fn config() -> SacConfig {
    SacConfig {
        hidden: vec![8],
        batch_size: 4,
        buffer_capacity: 50,
        ..SacConfig::default()
    }
}

/// An agent with 10 transitions stored, saved with its policy into `dir`.
pub fn saved_agent(dir: &Path) {
    let mut agent = Sac::new(4, 2, config()).unwrap();
    for k in 0..10 {
        let obs = [k as f64, 1.0, -1.0, 0.5];
        agent.observe(&obs, &[0.1, -0.1], 1.0, &obs, false);
    }
    agent.save(dir, serde_json::json!({})).unwrap();
    agent
        .policy()
        .unwrap()
        .save(dir, serde_json::json!({}))
        .unwrap();
}
