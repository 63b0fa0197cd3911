//! The band calibrated on the answers (`[learner.band_calibration]`): answers the model's band
//! calls unlikely widen it, by one factor on every variance; the means — the reference flown —
//! are the model's; a learner rebuilt from its log has the same band.

#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use auc_learner::{BandCalibration, Direction, FeedbackItem, GplvmConfig, Learner, Preference};

use common::space;

fn config(band: Option<BandCalibration>) -> GplvmConfig {
    GplvmConfig {
        latent_dims: 1,
        initial_iterations: 150,
        update_iterations: 20,
        restarts: Vec::new(),
        band_calibration: band,
        ..GplvmConfig::default()
    }
}

fn log_in(name: &str) -> std::path::PathBuf {
    common::scratch(&format!("band-{name}")).join("feedback.jsonl")
}

/// Item `k`: "increase" on PDP 0 and a given value on PDP 1, at its own moment.
fn item(k: usize) -> FeedbackItem {
    FeedbackItem {
        t: 0.5 + 0.7 * k as f64,
        observed: BTreeMap::from([
            (0, Preference::Direction(Direction::Increase)),
            (1, Preference::Value(0.4 + 0.1 * (k % 5) as f64)),
        ]),
    }
}

#[test]
fn answers_far_outside_the_band_widen_it_by_one_factor_and_leave_the_means() {
    let (plain_log, band_log) = (log_in("plain"), log_in("calibrated"));
    let band = BandCalibration {
        min_answers: 4,
        ..BandCalibration::default()
    };
    let mut plain = Learner::open(&plain_log, space(), config(None)).unwrap();
    let mut calibrated = Learner::open(&band_log, space(), config(Some(band.clone()))).unwrap();
    // The user keeps saying "increase" about a run that stays at 1.0 however the model moves:
    // a target far above what the model comes to believe.
    let applied = [1.0, 1.0];
    for k in 0..12 {
        plain.receive(item(k), Some(&applied)).unwrap();
        calibrated.receive(item(k), Some(&applied)).unwrap();
    }
    assert_eq!(plain.band_scale(), 1.0, "off: the model's band");
    let scale = calibrated.band_scale();
    assert!(scale > 1.0, "answers outside the band widen it: {scale}");
    let times: Vec<f64> = (0..11).map(f64::from).collect();
    let (p, c) = (
        plain.predict(&times).unwrap(),
        calibrated.predict(&times).unwrap(),
    );
    assert_eq!(p.mean, c.mean, "the means are the model's");
    for (pv, cv) in p.var.iter().flatten().zip(c.var.iter().flatten()) {
        assert_eq!(*cv, pv * (scale * scale));
    }
    drop(calibrated);
    let rebuilt = Learner::open(&band_log, space(), config(Some(band))).unwrap();
    assert_eq!(rebuilt.band_scale(), scale, "the log gives the same band");
    for log in [plain_log, band_log] {
        let _ = std::fs::remove_dir_all(log.parent().unwrap());
    }
}
