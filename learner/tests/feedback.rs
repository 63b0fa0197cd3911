//! Feedback items, their validation and conversion, and the durable log.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use auc_learner::{
    Direction, FeedbackError, FeedbackItem, FeedbackLog, GplvmConfig, Learner, LearnerError,
    PdpSpace, PdpSpec, Preference,
};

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
            axis("repulsive obstacle threshold", 0.1, 3.0, 1.0, 0.25),
            axis("local cluster size", 1.0, 12.0, 4.0, 1.0),
        ],
        episode_duration: 30.0,
    }
}

/// A test's own folder, removed when the test ends.
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = PathBuf;
    fn deref(&self) -> &PathBuf {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn scratch(name: &str) -> Scratch {
    static NEXT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("auc-feedback-{name}-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    Scratch(dir)
}

fn item(t: f64, pairs: &[(usize, Preference)]) -> FeedbackItem {
    FeedbackItem {
        t,
        observed: pairs.iter().copied().collect::<BTreeMap<_, _>>(),
    }
}

#[test]
fn directions_become_the_runs_value_plus_or_minus_the_step_clamped_into_range() {
    let space = space();
    let run = [1.0, 1.95, 1.0, 4.0];
    let sut = item(
        3.0,
        &[
            (0, Preference::Direction(Direction::Increase)),
            (1, Preference::Direction(Direction::Increase)),
            (2, Preference::Direction(Direction::Decrease)),
            (3, Preference::Direction(Direction::Keep)),
        ],
    );
    let sample = sut.resolve(&space, Some(&run)).unwrap();
    assert_eq!(sample.targets[&0], 1.3);
    assert_eq!(sample.targets[&1], 2.0, "clamped at the top of the range");
    assert_eq!(sample.targets[&2], 0.75);
    assert_eq!(sample.targets[&3], 4.0);
}

#[test]
fn a_direction_without_the_runs_values_is_refused() {
    let sut = item(3.0, &[(0, Preference::Direction(Direction::Increase))]);
    assert_eq!(
        sut.resolve(&space(), None),
        Err(FeedbackError::NoRunState { index: 0, t: 3.0 })
    );
}

#[test]
fn bad_items_are_refused_by_field() {
    let space = space();
    let err = |text: &str| {
        FeedbackItem::from_json(text, &space)
            .and_then(|i| Ok(i.resolve(&space, None)?))
            .unwrap_err()
            .to_string()
    };
    assert!(
        err(r#"{"t": 40, "observed": {"0": 1.0}}"#)
            .contains("t = 40 s is outside the episode [0, 30]")
    );
    assert!(err(r#"{"t": -1, "observed": {"0": 1.0}}"#).contains("outside the episode"));
    assert!(
        err(r#"{"t": 1, "observed": {"7": 1.0}}"#)
            .contains("observed[\"7\"] is not a PDP: this domain has PDPs 0 to 3")
    );
    assert!(err(r#"{"t": 1, "observed": {"x": 1.0}}"#).contains("observed[\"x\"] is not a PDP"));
    assert!(err(r#"{"t": 1, "observed": {"2": 9.0}}"#).contains(
        "observed[\"2\"] (repulsive obstacle threshold) = 9 is outside its range [0.1, 3]"
    ));
    assert!(
        err(r#"{"t": 1, "observed": {"0": NaN}}"#)
            .contains("line 1 column 28: NaN is not a number JSON can hold")
    );
    let malformed = err(r#"{"t": 1, "observed": {"0": 1.0}"#);
    assert!(
        malformed.contains("EOF while parsing") && !malformed.contains("JSON can hold"),
        "{malformed}"
    );
    assert!(err(r#"{"t": 1, "observed": {"0": "more"}}"#).contains("\"more\""));
    assert!(err(r#"{"t": 1, "observed": {}}"#).contains("names no PDP"));
    assert!(err(r#"{"observed": {"0": 1.0}}"#).contains("missing field \"t\""));
    assert!(
        err(r#"{"t": 1, "observed": {"0": 1.0}, "extra": 1}"#).contains("unknown field \"extra\"")
    );
    let nan = item(f64::NAN, &[(0, Preference::Value(1.0))]);
    assert!(matches!(
        nan.validate(&space),
        Err(FeedbackError::NotFinite { .. })
    ));
    let nan_value = item(1.0, &[(0, Preference::Value(f64::NAN))]);
    assert_eq!(
        nan_value.validate(&space).unwrap_err().to_string(),
        "observed[\"0\"] is NaN, expected a finite number"
    );
}

#[test]
fn the_log_reads_back_every_record_it_accepted() {
    let dir = scratch("roundtrip");
    let path = dir.join("feedback.jsonl");
    let space = space();
    let mut sut = FeedbackLog::open(&path, &space).unwrap();
    let first = item(1.0, &[(0, Preference::Value(2.0))]);
    let second = item(
        2.5,
        &[
            (1, Preference::Direction(Direction::Decrease)),
            (3, Preference::Value(6.0)),
        ],
    );
    for (it, run) in [(first, None), (second, Some([1.0, 1.0, 1.0, 4.0]))] {
        let sample = it
            .resolve(&space, run.as_ref().map(|r| r.as_slice()))
            .unwrap();
        sut.append(it, sample).unwrap();
    }
    let again = FeedbackLog::open(&path, &space).unwrap();
    assert_eq!(again.records(), sut.records());
    assert_eq!(again.records()[1].sample.targets[&1], 0.8);
}

#[test]
fn an_append_that_never_completed_is_cut_off_and_nothing_accepted_is_lost() {
    let dir = scratch("torn");
    let path = dir.join("feedback.jsonl");
    let space = space();
    let mut sut = FeedbackLog::open(&path, &space).unwrap();
    let it = item(1.0, &[(0, Preference::Value(2.0))]);
    sut.append(it.clone(), it.resolve(&space, None).unwrap())
        .unwrap();
    drop(sut);
    // A crash in the middle of writing the second line.
    let mut text = std::fs::read_to_string(&path).unwrap();
    text.push_str(r#"{"seq":1,"t":2.0,"obs"#);
    std::fs::write(&path, text).unwrap();
    let mut again = FeedbackLog::open(&path, &space).unwrap();
    assert_eq!(again.records().len(), 1);
    let it = item(3.0, &[(2, Preference::Value(1.5))]);
    again
        .append(it.clone(), it.resolve(&space, None).unwrap())
        .unwrap();
    assert_eq!(FeedbackLog::open(&path, &space).unwrap().records().len(), 2);
}

#[test]
fn a_corrupted_record_is_named_by_line() {
    let dir = scratch("corrupt");
    let path = dir.join("feedback.jsonl");
    std::fs::write(&path, "{\"seq\":0,\"t\":1.0,\"observed\":{\"0\":2.0},\"targets\":{\"0\":2.0}}\n{\"seq\":1,\"t\":99.0,\"observed\":{\"0\":2.0},\"targets\":{\"0\":2.0}}\n").unwrap();
    let message = FeedbackLog::open(&path, &space()).unwrap_err().to_string();
    assert!(
        message.contains("line 2") && message.contains("outside the episode"),
        "{message}"
    );
}

fn quick() -> GplvmConfig {
    GplvmConfig {
        initial_iterations: 60,
        update_iterations: 15,
        ..GplvmConfig::default()
    }
}

#[test]
fn a_refused_item_reaches_neither_the_log_nor_the_model() {
    let dir = scratch("refused");
    let mut sut = Learner::open(&dir.join("feedback.jsonl"), space(), quick()).unwrap();
    sut.receive(item(1.0, &[(0, Preference::Value(2.0))]), None)
        .unwrap();
    let before = sut.model().unwrap().params().unwrap();
    let refused = sut.receive(item(1.0, &[(2, Preference::Value(99.0))]), None);
    assert!(matches!(
        refused,
        Err(LearnerError::Feedback(FeedbackError::OutOfRange {
            index: 2,
            ..
        }))
    ));
    assert_eq!(sut.log().records().len(), 1);
    assert_eq!(sut.model().unwrap().len(), 1);
    assert_eq!(sut.model().unwrap().params().unwrap(), before);
}

#[test]
fn a_model_rebuilt_from_its_log_is_the_live_model_bit_for_bit() {
    let dir = scratch("rebuild");
    let path = dir.join("feedback.jsonl");
    let mut live = Learner::open(&path, space(), quick()).unwrap();
    let run = [1.2, 0.7, 1.0, 4.0];
    for k in 0..6 {
        let t = 2.0 + 4.0 * k as f64;
        let prefs = match k % 3 {
            0 => vec![
                (0, Preference::Direction(Direction::Increase)),
                (2, Preference::Value(1.5)),
            ],
            1 => vec![(1, Preference::Direction(Direction::Decrease))],
            _ => vec![
                (2, Preference::Direction(Direction::Keep)),
                (3, Preference::Value(5.0)),
            ],
        };
        live.receive(item(t, &prefs), Some(&run)).unwrap();
    }
    let rebuilt = Learner::open(&path, space(), quick()).unwrap();
    assert_eq!(
        rebuilt.model().unwrap().params().unwrap(),
        live.model().unwrap().params().unwrap()
    );
    let times = [0.0, 7.5, 15.0, 29.0];
    assert_eq!(
        rebuilt.predict(&times).unwrap(),
        live.predict(&times).unwrap()
    );
}

#[test]
fn the_model_is_refitted_from_scratch_each_time_the_log_doubles_and_warm_started_between() {
    let dir = scratch("schedule");
    let config = quick();
    let (first, update) = (config.initial_iterations, config.update_iterations);
    let mut sut = Learner::open(&dir.join("feedback.jsonl"), space(), config).unwrap();
    for n in 1..=9usize {
        let t = 1.0 + 3.0 * n as f64;
        sut.receive(
            item(t, &[(0, Preference::Value(1.0 + 0.2 * n as f64))]),
            None,
        )
        .unwrap();
        // A fresh fit at 1, 2, 4 and 8 items; an update's iterations on top for each item
        // since.
        let since = n - (1 << n.ilog2());
        let iterations: Vec<usize> = sut
            .model()
            .unwrap()
            .members()
            .iter()
            .map(|m| m.iterations())
            .collect();
        assert!(
            iterations.iter().all(|&i| i == first + since * update),
            "after {n} items: {iterations:?}"
        );
    }
}
