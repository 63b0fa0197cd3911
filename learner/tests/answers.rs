//! The answer likelihood: a direction is learned as what it says — the user's target lay above
//! ("increase") or below ("decrease") the value applied then — with a mistake rate; without it
//! an answer is its pseudo-target, with a fixed noise (given values keep the learned one), and
//! the value applied is not used. The log keeps them.

#![allow(clippy::unwrap_used)]

mod common;

use std::collections::BTreeMap;

use auc_learner::{
    AnswerLikelihood, Direction, FeedbackItem, Gplvm, GplvmConfig, Learner, Preference, Sample,
};

use common::space;

/// PDP 1's given values early in the episode; later, PDP 0's pseudo-targets at 1.0 said about
/// `applied` (below 1.0: "increase", above: "decrease"). The pseudo-targets, and so the
/// standardisation, are the same whatever `applied` is.
fn samples(applied: f64, about_unnamed: bool) -> Vec<Sample> {
    let mut out: Vec<Sample> = [0.5, 1.5, 2.5, 3.5]
        .iter()
        .map(|&t| Sample::new(t, BTreeMap::from([(1, 1.0)])))
        .collect();
    for t in [5.5, 6.5, 7.5, 8.5, 9.5] {
        let mut s = Sample::new(t, BTreeMap::from([(0, 1.0)]));
        s.about.insert(0, applied);
        if about_unnamed {
            // PDP 1 is not named here: a value about it must change nothing.
            s.about.insert(1, 0.3);
        }
        out.push(s);
    }
    out
}

fn fitted(samples: &[Sample], answers: Option<AnswerLikelihood>) -> Gplvm {
    fitted_as(
        samples,
        GplvmConfig {
            answer_likelihood: answers,
            ..GplvmConfig::default()
        },
    )
}

/// A small model (one latent dimension, 600 iterations) of `config` fitted to `samples`.
fn fitted_as(samples: &[Sample], config: GplvmConfig) -> Gplvm {
    let config = GplvmConfig {
        latent_dims: 1,
        initial_iterations: 600,
        ..config
    };
    let mut sut = Gplvm::new(&space(), samples, config).unwrap();
    sut.fit(sut.config().initial_iterations).unwrap();
    sut
}

/// A fresh folder for test `name`'s log.
fn scratch(name: &str) -> std::path::PathBuf {
    common::scratch(&format!("answers-{name}"))
}

/// A learner's settings for a short log: a small model, quickly fitted.
fn short_log(config: GplvmConfig) -> GplvmConfig {
    GplvmConfig {
        latent_dims: 1,
        initial_iterations: 50,
        update_iterations: 10,
        restarts: vec![],
        ..config
    }
}

/// PDP 0's predicted mean over the answers' part of the episode.
fn late_mean(model: &Gplvm) -> f64 {
    let times = [6.0, 7.0, 8.0, 9.0];
    let p = model.predict(&times).unwrap();
    p.mean.iter().map(|m| m[0]).sum::<f64>() / times.len() as f64
}

fn likelihood(mistake: f64) -> Option<AnswerLikelihood> {
    Some(AnswerLikelihood {
        mistake,
        ..AnswerLikelihood::default()
    })
}

#[test]
fn a_direction_moves_the_posterior_its_way_and_less_when_mistakes_are_likelier() {
    // Without the likelihood the applied values are not used: the same fit either way.
    let up = late_mean(&fitted(&samples(0.95, false), None));
    let down = late_mean(&fitted(&samples(1.05, false), None));
    assert_eq!(up, down);

    let shift = |mistake: f64| {
        let up = late_mean(&fitted(&samples(0.95, false), likelihood(mistake)));
        let down = late_mean(&fitted(&samples(1.05, false), likelihood(mistake)));
        (up, down)
    };
    let (up_sure, down_sure) = shift(0.02);
    let (up_unsure, down_unsure) = shift(0.3);
    assert!(
        up_sure > 1.0 && up_unsure > 1.0 && down_sure < 1.0 && down_unsure < 1.0,
        "increase about 0.95 → {up_sure:.4} / {up_unsure:.4}, decrease about 1.05 → \
         {down_sure:.4} / {down_unsure:.4} (mistake rate 0.02 / 0.3)"
    );
    assert!(
        up_unsure - down_unsure < up_sure - down_sure,
        "a likelier mistake moves it less: {} against {}",
        up_unsure - down_unsure,
        up_sure - down_sure
    );
}

#[test]
fn an_applied_value_of_a_pdp_not_named_changes_nothing() {
    let plain = fitted(&samples(0.95, false), likelihood(0.1));
    let extra = fitted(&samples(0.95, true), likelihood(0.1));
    let times = [1.0, 5.0, 9.0];
    let (a, b) = (
        plain.predict(&times).unwrap(),
        extra.predict(&times).unwrap(),
    );
    assert_eq!(a.mean, b.mean);
    assert_eq!(a.var, b.var);
}

#[test]
fn the_log_keeps_what_each_direction_was_said_about_and_refuses_a_bad_one() {
    let dir = scratch("about");
    let path = dir.join("feedback.jsonl");
    let config = short_log(GplvmConfig {
        answer_likelihood: likelihood(0.1),
        ..GplvmConfig::default()
    });
    let item = |t: f64, observed: &[(usize, Direction)]| FeedbackItem {
        t,
        observed: observed
            .iter()
            .map(|&(i, d)| (i, Preference::Direction(d)))
            .collect(),
    };
    let mut learner = Learner::open(&path, space(), config.clone()).unwrap();
    learner
        .receive(
            item(2.0, &[(0, Direction::Increase), (1, Direction::Keep)]),
            Some(&[0.7, 1.3]),
        )
        .unwrap();
    learner
        .receive(item(6.0, &[(1, Direction::Decrease)]), Some(&[0.9, 1.1]))
        .unwrap();
    let written: Vec<_> = learner.log().samples();
    assert_eq!(written[0].about, BTreeMap::from([(0, 0.7), (1, 1.3)]));
    assert_eq!(written[1].about, BTreeMap::from([(1, 1.1)]));
    drop(learner);
    let reopened = Learner::open(&path, space(), config.clone()).unwrap();
    assert_eq!(reopened.log().samples(), written);
    drop(reopened);

    // A value "about" a PDP that was not named with a direction is refused, naming it.
    let text = std::fs::read_to_string(&path).unwrap();
    let bad = text.replace("\"about\":{\"1\":1.1}", "\"about\":{\"0\":1.1}");
    assert_ne!(bad, text);
    std::fs::write(&path, bad).unwrap();
    let refused = Learner::open(&path, space(), config)
        .unwrap_err()
        .to_string();
    assert!(refused.contains("about[\"0\"]"), "{refused}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_answer_is_learned_at_its_moment_less_the_delay_and_the_log_keeps_that_moment() {
    let dir = scratch("delay");
    let path = dir.join("feedback.jsonl");
    let config = short_log(GplvmConfig {
        answer_delay: Some(0.75),
        ..GplvmConfig::default()
    });
    let increase = |t: f64| FeedbackItem {
        t,
        observed: BTreeMap::from([(0, Preference::Direction(Direction::Increase))]),
    };
    let mut learner = Learner::open(&path, space(), config.clone()).unwrap();
    assert_eq!(learner.moment_of(5.0), 4.25);
    // Never before the episode's start.
    assert_eq!(learner.moment_of(0.5), 0.0);
    learner.receive(increase(5.0), Some(&[0.7, 1.3])).unwrap();
    learner.receive(increase(0.5), Some(&[0.8, 1.3])).unwrap();
    let written = learner.log().samples();
    assert_eq!((written[0].t, written[1].t), (4.25, 0.0));
    // The item keeps the moment the user spoke.
    assert_eq!(learner.log().records()[0].item.t, 5.0);
    drop(learner);
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("\"about_t\":4.25"), "{text}");
    let reopened = Learner::open(&path, space(), config.clone()).unwrap();
    assert_eq!(reopened.log().samples(), written);
    drop(reopened);

    // Without a delay the log says nothing more.
    let plain = dir.join("plain.jsonl");
    let mut learner = Learner::open(
        &plain,
        space(),
        GplvmConfig {
            answer_delay: None,
            ..config.clone()
        },
    )
    .unwrap();
    learner.receive(increase(5.0), Some(&[0.7, 1.3])).unwrap();
    assert_eq!(learner.log().samples()[0].t, 5.0);
    assert!(!std::fs::read_to_string(&plain).unwrap().contains("about_t"));

    // A moment after the answer is refused, naming the field.
    std::fs::write(&path, text.replace("\"about_t\":4.25", "\"about_t\":6.0")).unwrap();
    let refused = Learner::open(&path, space(), config)
        .unwrap_err()
        .to_string();
    assert!(refused.contains("about_t"), "{refused}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// PDP 0's answers about the value applied, 1.0, as a walker user's first episode gave them:
/// "decrease" early in the episode, "keep" in the middle and at the end, "increase" late (the
/// pseudo-targets 0.8, 1.0 and 1.2: the axis's step is 0.2).
fn a_first_episodes_answers() -> Vec<Sample> {
    [(0.5, 0.8), (3.0, 1.0), (4.5, 1.0), (6.0, 1.2), (9.0, 1.0)]
        .iter()
        .map(|&(t, target)| {
            let mut s = Sample::new(t, BTreeMap::from([(0, target)]));
            s.about.insert(0, 1.0);
            s
        })
        .collect()
}

fn fitted_with(samples: &[Sample], answer_noise_fixed: bool) -> Gplvm {
    fitted_as(
        samples,
        GplvmConfig {
            answer_noise_fixed,
            ..GplvmConfig::default()
        },
    )
}

/// PDP 0's predicted mean where the user said "increase" less where it said "decrease".
fn late_less_early(model: &Gplvm) -> f64 {
    let p = model.predict(&[0.5, 6.0]).unwrap();
    p.mean[1][0] - p.mean[0][0]
}

#[test]
fn a_few_answers_move_the_reference_with_their_noise_fixed_and_given_values_keep_the_learned_one() {
    // With the answers' noise fixed the model follows them (the pseudo-targets lie 0.4
    // apart); with it learned from them it explains them all by one value and a noise, and the
    // reference does not move.
    let answers = a_first_episodes_answers();
    let fixed = late_less_early(&fitted_with(&answers, true));
    let learned = late_less_early(&fitted_with(&answers, false));
    assert!(
        fixed > 0.15 && fixed > learned + 0.1,
        "increase less decrease: {fixed:.4} with the answers' noise fixed, {learned:.4} learned"
    );

    // Given values (no value applied): the same model either way, bit for bit.
    let values: Vec<Sample> = answers
        .iter()
        .map(|s| Sample::new(s.t, s.targets.clone()))
        .collect();
    let (a, b) = (fitted_with(&values, true), fitted_with(&values, false));
    let times = [1.0, 4.0, 7.0];
    assert_eq!(
        a.predict(&times).unwrap().mean,
        b.predict(&times).unwrap().mean
    );
    assert_eq!(a.noise_variances().unwrap(), b.noise_variances().unwrap());
}
