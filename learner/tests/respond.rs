//! A learner that answers sooner (`Learner::respond_after`, the learner node's interactive
//! mode): a new item's warm-started update runs a part of its iterations at once, and a refit
//! answers with an interim model — the prediction moves — and the rest runs later; run to its
//! end, in any parts, the model is the one the plain learner has, to the bit, and the one a
//! rebuild from the log gives.

#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use auc_learner::{Direction, FeedbackItem, GplvmConfig, Learner, Preference};

use common::space;

/// Two starts (so the members train on threads), short fits: 200 iterations a refit (more than
/// the interim model's 100), 30 an update.
fn config() -> GplvmConfig {
    GplvmConfig {
        latent_dims: 1,
        initial_iterations: 200,
        update_iterations: 30,
        restarts: vec![0.2],
        ..GplvmConfig::default()
    }
}

/// Item `k`: "increase" PDP 0 and a value for PDP 1 at its own moment.
fn item(k: usize) -> FeedbackItem {
    FeedbackItem {
        t: 1.0 + 1.7 * k as f64,
        observed: BTreeMap::from([
            (0, Preference::Direction(Direction::Increase)),
            (1, Preference::Value(0.5 + 0.2 * k as f64)),
        ]),
    }
}

fn log_in(name: &str) -> std::path::PathBuf {
    common::scratch(&format!("respond-{name}")).join("feedback.jsonl")
}

/// The prediction's means on a grid, as bits.
fn bits(learner: &Learner) -> Vec<u64> {
    let times: Vec<f64> = (0..21).map(|k| 0.5 * k as f64).collect();
    let p = learner.predict(&times).unwrap();
    p.mean
        .iter()
        .chain(&p.var)
        .flatten()
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn an_update_in_parts_moves_the_prediction_at_once_and_ends_where_the_plain_one_does() {
    let (plain_log, soon_log) = (log_in("plain"), log_in("soon"));
    let mut plain = Learner::open(&plain_log, space(), config()).unwrap();
    let mut soon = Learner::open(&soon_log, space(), config()).unwrap();
    soon.respond_after(Some(5));
    let applied = [1.0, 1.0];
    // Item 0, the 1st sample, is a refit: an interim model at once (the prediction leaves the
    // defaults), the fresh starts' 200 iterations later.
    let defaults = bits(&soon);
    plain.receive(item(0), Some(&applied)).unwrap();
    soon.receive(item(0), Some(&applied)).unwrap();
    assert!(soon.updating(), "the refit runs later");
    let interim = bits(&soon);
    assert_ne!(interim, defaults, "the interim model answers the item");
    assert_ne!(interim, bits(&plain), "and is not the refit");
    let parts: Vec<bool> = (0..3).map(|_| soon.continue_update(80).unwrap()).collect();
    assert_eq!(parts, [false, false, true], "200 iterations in parts of 80");
    assert!(!soon.updating());
    assert_eq!(bits(&soon), bits(&plain), "the same refit as in one call");
    // Item 1, the 2nd sample, another refit: the old model, warm-started with it, answers.
    plain.receive(item(1), Some(&applied)).unwrap();
    soon.receive(item(1), Some(&applied)).unwrap();
    assert!(soon.updating());
    assert_ne!(bits(&soon), bits(&plain));
    while !soon.continue_update(70).unwrap() {}
    assert_eq!(bits(&soon), bits(&plain));
    let before = bits(&soon);
    // The 3rd: a warm-started update, 5 of its 30 iterations at once.
    plain.receive(item(2), Some(&applied)).unwrap();
    soon.receive(item(2), Some(&applied)).unwrap();
    assert!(soon.updating());
    let first = bits(&soon);
    assert_ne!(first, before, "the prediction moves with the first part");
    assert_ne!(first, bits(&plain), "and is not yet the whole update");
    // The other 25 in parts of 10: done on the third.
    let parts: Vec<bool> = (0..3).map(|_| soon.continue_update(10).unwrap()).collect();
    assert_eq!(parts, [false, false, true]);
    assert!(!soon.updating());
    assert!(!soon.continue_update(10).unwrap(), "nothing under way");
    assert_eq!(bits(&soon), bits(&plain), "the same model as in one call");
    // An item that comes while an update or a refit is under way finishes it first. (The 4th
    // sample is a refit, the 5th and 6th warm-started updates.)
    for k in 3..6 {
        plain.receive(item(k), Some(&applied)).unwrap();
    }
    soon.receive(item(3), Some(&applied)).unwrap();
    assert!(
        !soon.continue_update(20).unwrap(),
        "20 of the refit's 60 done"
    );
    soon.receive(item(4), Some(&applied)).unwrap();
    assert!(!soon.continue_update(7).unwrap(), "12 of 30 done");
    soon.receive(item(5), Some(&applied)).unwrap();
    assert!(soon.updating());
    while !soon.continue_update(4).unwrap() {}
    assert_eq!(bits(&soon), bits(&plain));
    // And the log rebuilds it.
    drop(soon);
    let rebuilt = Learner::open(&soon_log, space(), config()).unwrap();
    assert_eq!(bits(&rebuilt), bits(&plain));
    for log in [plain_log, soon_log] {
        let _ = std::fs::remove_dir_all(log.parent().unwrap());
    }
}
