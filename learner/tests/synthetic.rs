//! The synthetic tasks: the smooth one as before, and two of another structure — raw units of
//! unequal scales; answers bunched in time with PDPs named rarely.

use auc_learner::synthetic::{Generator, Synthetic, grid, truth};

#[test]
fn the_smooth_task_is_the_one_the_defaults_were_tuned_on_and_the_others_differ() {
    let old = Synthetic::generate(7, 50);
    let smooth = Generator::Smooth.generate(7, 50);
    assert_eq!(old.samples, smooth.samples);
    assert_eq!(Generator::Smooth.truth(12.3), truth(12.3));
    for g in [Generator::Raw, Generator::Bunched] {
        assert_ne!(g.truth(12.3), truth(12.3), "{}", g.name());
        assert_eq!(Generator::from_name(g.name()), Ok(g));
    }
    let e = Generator::from_name("jagged").unwrap_err();
    assert!(e.contains("jagged") && e.contains("bunched"), "{e}");
}

#[test]
fn raw_units_have_unequal_scales_and_errors_are_measured_in_them() {
    let g = Generator::Raw;
    let times = grid();
    let truths: Vec<[f64; 4]> = times.iter().map(|&t| g.truth(t)).collect();
    let span = |d: usize| {
        let v = truths.iter().map(|p| p[d]);
        v.clone().fold(f64::MIN, f64::max) - v.fold(f64::MAX, f64::min)
    };
    // Metres around 12, fractions of a second, hundreds of newtons: outside [0, 1] and unequal.
    assert!(
        truths
            .iter()
            .all(|p| p[0] > 5.0 && p[2] >= 0.0 && p[2] <= 300.0)
    );
    assert!(span(2) > 100.0 && span(1) < 1.0, "{} {}", span(2), span(1));
    // The truth itself has no error; an error of one scale on every PDP is 1.
    let exact: Vec<Vec<f64>> = truths.iter().map(|p| p.to_vec()).collect();
    assert_eq!(g.trajectory_rmse(&times, &exact), 0.0);
    let off: Vec<Vec<f64>> = truths
        .iter()
        .map(|p| p.iter().zip(g.scale()).map(|(v, s)| v + s).collect())
        .collect();
    assert!((g.trajectory_rmse(&times, &off) - 1.0).abs() < 1e-12);
}

#[test]
fn bunched_answers_come_in_three_bursts_and_name_the_last_pdp_rarely() {
    let data = Generator::Bunched.generate(3, 400);
    let mut times: Vec<f64> = data.samples.iter().map(|s| s.t).collect();
    times.sort_by(f64::total_cmp);
    // At most three clusters: fewer than three gaps of more than 5 s between successive times.
    let gaps = times.windows(2).filter(|w| w[1] - w[0] > 5.0).count();
    assert!(gaps <= 2, "{gaps} gaps");
    let named = |d: usize| {
        data.samples
            .iter()
            .filter(|s| s.targets.contains_key(&d))
            .count()
    };
    assert!(named(3) < 40 && named(0) > 150, "{} {}", named(3), named(0));
    // What the user left out is what the hidden entries list.
    let hidden = data
        .samples
        .iter()
        .map(|s| 4 - s.targets.len())
        .sum::<usize>();
    assert_eq!(hidden, data.hidden.len());
}
