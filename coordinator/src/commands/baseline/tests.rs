#![allow(clippy::unwrap_used)]

use super::*;

/// The environment of `domain` with user 3 under the default configuration.
fn env(domain: &str) -> UserBiasedEnv {
    user_biased(&AucConfig::default(), domain, 3).unwrap()
}

#[test]
fn the_distance_is_in_units_of_each_pdps_range_and_nothing_before_the_settling_time() {
    let walker = env("walker-walk");
    assert_eq!(walker.time().settle, 3.0);
    let span = walker.spans()[0];
    let target = walker.target().at(5.0)[0];
    // A whole range off: 1; half of it: a quarter; on target: 0.
    assert!((walker.distance(5.0, &[target + span]) - 1.0).abs() < 1e-12);
    assert!((walker.distance(5.0, &[target - 0.5 * span]) - 0.25).abs() < 1e-12);
    assert_eq!(walker.distance(5.0, &[target]), 0.0);
    // Before the walker has settled, nothing is judged, however far off.
    assert_eq!(walker.distance(2.9, &[target + span]), 0.0);
    // The swarm's four PDPs, each a tenth of its own range off, from its first moment.
    let swarm = env("drone-swarm");
    assert_eq!(swarm.time().settle, 0.0);
    let shown: Vec<f64> = swarm
        .target()
        .at(0.0)
        .iter()
        .zip(swarm.spans())
        .map(|(t, s)| t + 0.1 * s)
        .collect();
    assert!((swarm.distance(0.0, &shown) - 4.0 * 0.01).abs() < 1e-12);
}

/// A checkpoint folder holding `name`, complete or not.
fn checkpoint(dir: &Path, name: &str, whole: bool) {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(dir.join("which"), name).unwrap();
    if whole {
        std::fs::write(dir.join(COMPLETE), "").unwrap();
    }
}

#[test]
fn a_save_stopped_between_its_renames_leaves_a_whole_checkpoint_that_is_found() {
    let out = std::env::temp_dir().join(format!("auc-checkpoints-{}", std::process::id()));
    let which = |dir: &Path| std::fs::read_to_string(dir.join("which")).unwrap();
    let case = |setup: &dyn Fn(&Path)| {
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).unwrap();
        setup(&out);
        checkpoint_in(&out).unwrap().map(|dir| {
            assert_eq!(dir, out.join("checkpoint"));
            which(&dir)
        })
    };
    // Nothing saved yet; a save stopped before its marker: nothing whole.
    assert_eq!(case(&|_| {}), None);
    assert_eq!(
        case(&|o| checkpoint(&o.join("checkpoint.new"), "new", false)),
        None
    );
    // The usual case, with a partial next one beside it: the whole one.
    let usual = case(&|o| {
        checkpoint(&o.join("checkpoint"), "current", true);
        checkpoint(&o.join("checkpoint.new"), "new", false);
    });
    assert_eq!(usual.as_deref(), Some("current"));
    // Stopped after the old one went aside, before the new one moved in: the new one.
    let between = case(&|o| {
        checkpoint(&o.join("checkpoint.old"), "old", true);
        checkpoint(&o.join("checkpoint.new"), "new", true);
    });
    assert_eq!(between.as_deref(), Some("new"));
    // Only the old one whole (the new one's marker never written): the old one, taking
    // the place of a partial current folder.
    let old = case(&|o| {
        checkpoint(&o.join("checkpoint"), "partial", false);
        checkpoint(&o.join("checkpoint.old"), "old", true);
    });
    assert_eq!(old.as_deref(), Some("old"));
    assert!(!out.join("checkpoint.old").exists());
    std::fs::remove_dir_all(&out).unwrap();
}
