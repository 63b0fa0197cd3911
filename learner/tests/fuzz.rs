//! Fuzzing the parsers of feedback a user (or a client) can send: mutated feedback items and
//! mutated log files parse or are refused, never panic, and what is accepted is valid.

#![allow(clippy::unwrap_used)]

use auc_ipc::fuzz;
use auc_learner::{FeedbackItem, FeedbackLog, PdpSpace, PdpSpec};
use proptest::prelude::*;

fn space() -> PdpSpace {
    let axis = |name: &str, low, high, default, step| PdpSpec {
        name: name.into(),
        low,
        high,
        default,
        step,
        integer: false,
        unit: String::new(),
    };
    PdpSpace {
        axes: vec![
            axis("attractive centroid threshold", 0.2, 4.0, 1.2, 0.3),
            axis("repulsive centroid threshold", 0.1, 2.0, 0.7, 0.2),
            axis("local cluster size", 1.0, 12.0, 4.0, 1.0),
        ],
        episode_duration: 30.0,
    }
}

const ITEMS: [&str; 3] = [
    r#"{"t": 3.5, "observed": {"0": "increase", "2": 1.25}}"#,
    r#"{"t": 0, "observed": {"1": "keep"}}"#,
    r#"{"t": 29.75, "observed": {"0": 0.2, "1": "decrease", "2": 12}}"#,
];

/// Two records as the log writes them.
fn valid_log() -> String {
    let dir = std::env::temp_dir().join(format!("auc-fuzz-log-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("seed.jsonl");
    let _ = std::fs::remove_file(&path);
    let space = space();
    let mut log = FeedbackLog::open(&path, &space).unwrap();
    for text in &ITEMS[..2] {
        let item = FeedbackItem::from_json(text, &space).unwrap();
        let sample = item.resolve(&space, Some(&[1.0, 1.0, 4.0])).unwrap();
        log.append(item, sample).unwrap();
    }
    let text = std::fs::read_to_string(&path).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    text
}

proptest! {
    #![proptest_config(fuzz::config("a_mutated_feedback_item_parses_or_is_refused", 4000))]

    #[test]
    fn a_mutated_feedback_item_parses_or_is_refused(
        which in 0..ITEMS.len(),
        edits in fuzz::edits(6),
    ) {
        let space = space();
        let text = fuzz::apply(ITEMS[which], &edits);
        if let Ok(item) = FeedbackItem::from_json(&text, &space)
            && let Ok(sample) = item.resolve(&space, Some(&[1.0, 1.0, 4.0]))
        {
            prop_assert!((0.0..=30.0).contains(&sample.t), "{text}");
            for (&d, &v) in &sample.targets {
                let axis = &space.axes[d];
                prop_assert!(v.is_finite() && v >= axis.low && v <= axis.high, "{text}");
            }
        }
    }
}

proptest! {
    #![proptest_config(fuzz::config("a_mutated_log_file_opens_or_is_refused", 300))]

    #[test]
    fn a_mutated_log_file_opens_or_is_refused(edits in fuzz::edits(4)) {
        let space = space();
        let dir = std::env::temp_dir().join(format!("auc-fuzz-open-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("feedback.jsonl");
        std::fs::write(&path, fuzz::apply(&valid_log(), &edits)).unwrap();
        if let Ok(log) = FeedbackLog::open(&path, &space) {
            for record in log.records() {
                prop_assert!(record.sample.targets.values().all(|v| v.is_finite()));
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
