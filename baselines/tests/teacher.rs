//! B-Pref's teacher on hand-made segment pairs, one irrationality at a time.

#![allow(clippy::unwrap_used)]

use auc_baselines::{Label, Segment, Teacher, TeacherConfig};

/// A segment of `h` steps with constant reward `r` and PDP distance `e`.
fn flat(h: usize, r: f64, e: f64) -> Segment {
    Segment::new(vec![r; h], vec![e; h]).unwrap()
}

fn labels(teacher: &mut Teacher, pairs: &[(Segment, Segment)]) -> Vec<Label> {
    teacher
        .label(pairs)
        .unwrap()
        .labels
        .into_iter()
        .map(|(_, l)| l)
        .collect()
}

#[test]
fn a_rational_teacher_prefers_the_higher_return_and_a_tie_the_first() {
    let mut teacher = Teacher::new(TeacherConfig::oracle(), 0).unwrap();
    let pairs = vec![
        (flat(50, 1.0, 0.0), flat(50, 0.5, 0.0)),
        (flat(50, 0.2, 0.0), flat(50, 0.3, 0.0)),
        (flat(50, 0.4, 0.0), flat(50, 0.4, 0.0)),
    ];
    assert_eq!(
        labels(&mut teacher, &pairs),
        [Label::First, Label::Second, Label::First]
    );
    assert_eq!(teacher.counts().asked, 3);
    assert_eq!(teacher.counts().labelled, 3);
}

#[test]
fn with_beta_one_the_teacher_prefers_the_better_with_probability_sigmoid_of_the_gap() {
    let mut teacher = Teacher::new(TeacherConfig::noisy(), 7).unwrap();
    // Returns 0.5 apart over 50 steps (0.01 per step): P(second) = σ(0.5) = 0.6225.
    let pairs: Vec<_> = (0..20_000)
        .map(|_| (flat(50, 0.0, 0.0), flat(50, 0.01, 0.0)))
        .collect();
    let got = labels(&mut teacher, &pairs);
    let second = got.iter().filter(|l| **l == Label::Second).count() as f64 / got.len() as f64;
    let want = 1.0 / (1.0 + (-0.5f64).exp());
    // 4 standard errors of a frequency of 20 000 draws.
    let tolerance = 4.0 * (want * (1.0 - want) / 20_000.0).sqrt();
    assert!(
        (second - want).abs() < tolerance,
        "second preferred {second}, σ(0.5) = {want}"
    );
}

#[test]
fn mistakes_flip_about_their_fraction_of_the_labels() {
    let mut teacher = Teacher::new(TeacherConfig::mistake(), 3).unwrap();
    let pairs: Vec<_> = (0..20_000)
        .map(|_| (flat(50, 1.0, 0.0), flat(50, 0.0, 0.0)))
        .collect();
    let got = labels(&mut teacher, &pairs);
    let flipped = got.iter().filter(|l| **l == Label::Second).count() as f64 / got.len() as f64;
    let tolerance = 4.0 * (0.1f64 * 0.9 / 20_000.0).sqrt();
    assert!((flipped - 0.1).abs() < tolerance, "flipped {flipped}");
}

#[test]
fn skipping_drops_the_pairs_under_the_threshold_and_counts_them() {
    let mut teacher = Teacher::new(TeacherConfig::skip(), 0).unwrap();
    // Mean episode return 200 over 1000 steps, segments of 50: margin 10, threshold 1.
    teacher.set_margin(200.0, 50, 1000).unwrap();
    assert_eq!(teacher.thresholds(), (1.0, 0.0));
    let pairs = vec![
        (flat(50, 0.01, 0.0), flat(50, 0.015, 0.0)), // returns 0.5 and 0.75: skipped
        (flat(50, 0.01, 0.0), flat(50, 0.03, 0.0)),  // 0.5 and 1.5: labelled
        (flat(50, 0.0195, 0.0), flat(50, 0.001, 0.0)), // 0.975 and 0.05: skipped
    ];
    let round = teacher.label(&pairs).unwrap();
    assert_eq!(round.asked, 3);
    assert_eq!(round.skipped, 2);
    assert_eq!(round.labels, [(1, Label::Second)]);
    let counts = teacher.counts();
    assert_eq!((counts.asked, counts.labelled, counts.skipped), (3, 1, 2));
}

#[test]
fn close_pairs_are_labelled_equal_with_the_soft_target() {
    let mut teacher = Teacher::new(TeacherConfig::equal(), 0).unwrap();
    teacher.set_margin(200.0, 50, 1000).unwrap();
    let pairs = vec![
        (flat(50, 0.10, 0.0), flat(50, 0.11, 0.0)), // 5.0 vs 5.5: within 1
        (flat(50, 0.10, 0.0), flat(50, 0.14, 0.0)), // 5.0 vs 7.0: not
    ];
    let got = labels(&mut teacher, &pairs);
    assert_eq!(got, [Label::Equal, Label::Second]);
    assert_eq!(Label::Equal.target(), [0.5, 0.5]);
}

#[test]
fn equal_overrides_a_mistake() {
    let config = TeacherConfig {
        eps_equal: 0.1,
        eps_mistake: 1.0,
        ..TeacherConfig::oracle()
    };
    let mut teacher = Teacher::new(config, 0).unwrap();
    teacher.set_margin(200.0, 50, 1000).unwrap();
    let pairs = vec![
        (flat(50, 0.10, 0.0), flat(50, 0.11, 0.0)),
        (flat(50, 0.10, 0.0), flat(50, 0.14, 0.0)),
    ];
    assert_eq!(labels(&mut teacher, &pairs), [Label::Equal, Label::First]);
}

#[test]
fn a_myopic_teacher_weighs_late_steps_more() {
    // Same undiscounted return; the first segment earns early, the second late.
    let mut early = vec![0.0; 50];
    early[0] = 1.0;
    let mut late = vec![0.0; 50];
    late[49] = 1.0;
    let pairs = vec![(
        Segment::new(early, vec![0.0; 50]).unwrap(),
        Segment::new(late, vec![0.0; 50]).unwrap(),
    )];
    let mut myopic = Teacher::new(TeacherConfig::myopic(), 0).unwrap();
    assert_eq!(labels(&mut myopic, &pairs), [Label::Second]);
    let weighted = myopic.weighted_return(&pairs[0].0);
    assert!((weighted - 0.9f64.powi(49)).abs() < 1e-15, "{weighted}");
    let mut oracle = Teacher::new(TeacherConfig::oracle(), 0).unwrap();
    assert_eq!(labels(&mut oracle, &pairs), [Label::First]);
}

#[test]
fn the_biased_return_prefers_pdps_closer_to_the_target_even_at_a_lower_task_return() {
    // First: task reward 1.0 per step, two PDPs 0.4 and 0.6 off; second: 0.8 per step, on
    // target. The step's distance is the sum of squares (0.52), not the mean (0.5), the
    // largest (0.6) or the sum (1.0) of the gaps.
    let targets = vec![vec![1.0, 2.0]; 50];
    let off: Vec<Vec<f64>> = vec![vec![1.4, 1.4]; 50];
    let first = Segment::from_pdps(vec![1.0; 50], &targets, &off).unwrap();
    let second = Segment::from_pdps(vec![0.8; 50], &targets, &targets).unwrap();
    assert!(
        (first.pdp_error()[0] - 0.52).abs() < 1e-12,
        "{}",
        first.pdp_error()[0]
    );
    let pairs = vec![(first, second)];
    let mut biased = Teacher::new(TeacherConfig::oracle(), 0).unwrap();
    assert_eq!(labels(&mut biased, &pairs), [Label::Second]);
    let mut unbiased = Teacher::new(TeacherConfig::oracle().unbiased(), 0).unwrap();
    assert_eq!(labels(&mut unbiased, &pairs), [Label::First]);
}

#[test]
fn thresholds_are_margin_times_eps_in_every_round_unless_the_quirk_is_asked_for() {
    let mut ours = Teacher::new(TeacherConfig::skip(), 0).unwrap();
    let mut bpref = Teacher::new(
        TeacherConfig {
            squared_thresholds: true,
            ..TeacherConfig::skip()
        },
        0,
    )
    .unwrap();
    for teacher in [&mut ours, &mut bpref] {
        teacher.set_margin(200.0, 50, 1000).unwrap();
        assert!((teacher.thresholds().0 - 1.0).abs() < 1e-12);
        teacher.set_margin(-200.0, 50, 1000).unwrap();
    }
    assert!((ours.thresholds().0 - 1.0).abs() < 1e-12);
    assert!((bpref.thresholds().0 - 0.1).abs() < 1e-12);
}

#[test]
fn bad_input_is_refused_naming_it_and_nothing_is_counted() {
    assert!(Segment::new(vec![], vec![]).is_err());
    let error = Segment::new(vec![0.0, f64::NAN], vec![0.0, 0.0]).unwrap_err();
    assert!(error.to_string().contains("step 1"), "{error}");
    let error = Segment::new(vec![0.0], vec![-1.0]).unwrap_err();
    assert!(error.to_string().contains("≥ 0"), "{error}");
    let error = Teacher::new(
        TeacherConfig {
            gamma: 0.0,
            ..TeacherConfig::oracle()
        },
        0,
    )
    .unwrap_err();
    assert!(error.to_string().contains("teacher.gamma"), "{error}");
    let mut teacher = Teacher::new(TeacherConfig::oracle(), 0).unwrap();
    let error = teacher
        .label(&[
            (flat(50, 1.0, 0.0), flat(50, 0.0, 0.0)),
            (flat(50, 1.0, 0.0), flat(49, 0.0, 0.0)),
        ])
        .unwrap_err();
    assert!(error.to_string().contains("query 1"), "{error}");
    assert_eq!(teacher.counts().asked, 0);
    assert!(teacher.set_margin(f64::INFINITY, 50, 1000).is_err());
}

#[test]
fn one_seed_gives_the_same_labels() {
    let pairs: Vec<_> = (0..200)
        .map(|k| (flat(50, 0.0, 0.0), flat(50, 0.001 * k as f64, 0.0)))
        .collect();
    let config = TeacherConfig {
        eps_mistake: 0.2,
        ..TeacherConfig::noisy()
    };
    let a = Teacher::new(config, 11).unwrap().label(&pairs).unwrap();
    let b = Teacher::new(config, 11).unwrap().label(&pairs).unwrap();
    assert_eq!(a, b);
}

#[test]
fn the_biased_return_subtracts_its_weight_times_the_squared_distance_for_either_sign_of_reward() {
    // Two steps; the shown PDPs miss the target by a quarter and by a half
    // on the first step, by nothing on the second: squared distances 0.0625 + 0.25 and 0.
    let target = vec![vec![1.0, 2.0], vec![1.0, 2.0]];
    let shown = vec![vec![1.25, 1.5], vec![1.0, 2.0]];
    for reward in [0.5, -0.5] {
        let segment = Segment::from_pdps(vec![reward, reward], &target, &shown).unwrap();
        for w in [1.0, 4.0, 0.0] {
            let teacher = Teacher::new(
                TeacherConfig {
                    bias_weight: w,
                    ..TeacherConfig::oracle()
                },
                0,
            )
            .unwrap();
            let steps = teacher.step_rewards(&segment);
            assert!(
                (steps[0] - (reward - w * 0.3125)).abs() < 1e-12,
                "{steps:?}"
            );
            assert_eq!(steps[1], reward, "no distance, no cost");
            assert!((teacher.segment_return(&segment) - (2.0 * reward - w * 0.3125)).abs() < 1e-12);
        }
    }
    // The unbiased teacher ignores the distance whatever the weight; a negative weight is refused.
    let unbiased = TeacherConfig {
        bias_weight: 4.0,
        ..TeacherConfig::oracle().unbiased()
    };
    let segment = Segment::from_pdps(vec![0.5, 0.5], &target, &shown).unwrap();
    assert_eq!(
        Teacher::new(unbiased, 0).unwrap().segment_return(&segment),
        1.0
    );
    let negative = TeacherConfig {
        bias_weight: -1.0,
        ..TeacherConfig::oracle()
    };
    let e = Teacher::new(negative, 0).unwrap_err();
    assert!(e.to_string().contains("teacher.bias_weight"), "{e}");
}
