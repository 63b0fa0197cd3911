//! MRAC against Åström & Wittenmark's example 5.7, the Lyapunov function along trajectories,
//! convergence on a constant reference, and a switching reference.

#![allow(clippy::unwrap_used)]

use auc_controller::mrac::{
    AdaptationLaw, AdaptiveController, Input, LinearPlant, Mrac, ReferenceModel, simulate_scalar,
    solve_lyapunov,
};
use auc_controller::schedule::{piecewise_constant, segment_at};
use nalgebra::{DMatrix, DVector};

/// Åström & Wittenmark, Adaptive Control, example 5.7: `ẏ = −y + 0.5u`, `ẏm = −2ym + 2r`, `r` a
/// unit square wave of period 20 s, zero initial state. The matching gains are `θ1 = bm/b = 4`,
/// `θ2 = (am − a)/b = 2`.
fn example_5_7(gamma: f64) -> Mrac {
    Mrac::new(
        LinearPlant::scalar(1.0, 0.5),
        ReferenceModel::scalar(2.0, 2.0),
        AdaptationLaw::scalar(gamma, 0.5),
    )
    .unwrap()
}

const SQUARE: Input = Input::Square {
    amplitude: 1.0,
    period: 20.0,
};

fn rms_error_over_last_period(trace: &auc_controller::mrac::ScalarTrace) -> f64 {
    let last = trace
        .t
        .iter()
        .filter(|&&t| t >= trace.t[trace.t.len() - 1] - 20.0)
        .count();
    let n = trace.t.len();
    let se: f64 = (n - last..n)
        .map(|k| (trace.y[k] - trace.ym[k]).powi(2))
        .sum();
    (se / last as f64).sqrt()
}

#[test]
fn the_gains_approach_the_matching_gains_faster_and_tracking_improves_as_gamma_grows() {
    let mut previous: Option<(f64, f64)> = None;
    for gamma in [1.0, 5.0, 25.0] {
        let trace = simulate_scalar(&mut example_5_7(gamma), SQUARE, 0.01, 200.0).unwrap();
        let k = trace.t.len() - 1;
        let gap = (trace.phi1[k] - 4.0).abs() + (trace.phi2[k] - 2.0).abs();
        let error = rms_error_over_last_period(&trace);
        if let Some((previous_gap, previous_error)) = previous {
            assert!(
                gap < previous_gap,
                "γ = {gamma}: gain gap {gap} not below {previous_gap}"
            );
            assert!(
                error < previous_error,
                "γ = {gamma}: error {error} not below {previous_error}"
            );
        }
        previous = Some((gap, error));
    }
    let (gap, error) = previous.unwrap();
    assert!(
        gap < 0.05,
        "at γ = 25 the gains are within 0.05 of (4, 2): {gap}"
    );
    assert!(error < 0.01, "and the model is tracked: {error}");
}

#[test]
fn the_lyapunov_function_never_increases_along_a_trajectory() {
    let mut sut = example_5_7(5.0);
    let mut v = sut.lyapunov_value().unwrap();
    for k in 0..20_000 {
        let t = k as f64 * 0.005;
        sut.step(&DVector::from_element(1, SQUARE.at(t)), 0.005)
            .unwrap();
        let next = sut.lyapunov_value().unwrap();
        assert!(next <= v + 1e-9, "V rose from {v} to {next} at t = {t}");
        v = next;
    }
}

#[test]
fn on_a_constant_reference_the_tracking_error_converges() {
    let mut sut = example_5_7(2.0);
    let trace = simulate_scalar(&mut sut, Input::Constant(1.0), 0.01, 100.0).unwrap();
    let k = trace.t.len() - 1;
    assert!(
        (trace.y[k] - trace.ym[k]).abs() < 1e-3,
        "e = {}",
        trace.y[k] - trace.ym[k]
    );
    assert!((trace.ym[k] - 1.0).abs() < 1e-6);
}

#[test]
fn the_lyapunov_law_of_a_vector_plant_keeps_v_falling_and_tracks() {
    // Two coupled states, full A, two inputs; B = B̂ Λ with Λ = diag(2, 0.5).
    let plant = LinearPlant {
        a: DMatrix::from_row_slice(2, 2, &[0.5, -0.3, 0.2, 1.0]),
        b: DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 0.5]),
    };
    let model = ReferenceModel {
        a: DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 3.0]),
        b: DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 3.0]),
    };
    let law = AdaptationLaw::lyapunov(&model, DMatrix::identity(2, 2), 10.0).unwrap();
    let mut sut = Mrac::new(plant, model, law).unwrap();
    let mut v = sut.lyapunov_value().unwrap();
    for k in 0..40_000 {
        let t = k as f64 * 0.005;
        let r = DVector::from_row_slice(&[
            SQUARE.at(t),
            Input::Square {
                amplitude: 0.5,
                period: 13.0,
            }
            .at(t),
        ]);
        sut.step(&r, 0.005).unwrap();
        let next = sut.lyapunov_value().unwrap();
        assert!(next <= v + 1e-9, "V rose from {v} to {next} at t = {t}");
        v = next;
    }
    let e = &sut.state.s - &sut.state.sm;
    assert!(e.norm() < 0.05, "tracking error {e}");
}

#[test]
fn the_lyapunov_equation_is_solved() {
    let f = DMatrix::from_row_slice(2, 2, &[-2.0, 1.0, 0.0, -3.0]);
    let p = solve_lyapunov(&f, &DMatrix::identity(2, 2)).unwrap();
    let residual = f.transpose() * &p + &p * &f + DMatrix::<f64>::identity(2, 2);
    assert!(residual.norm() < 1e-12);
    assert!(p.symmetric_eigenvalues().iter().all(|&l| l > 0.0));
}

#[test]
fn an_unstable_reference_model_is_refused() {
    let model = ReferenceModel::scalar(-1.0, 1.0);
    assert!(AdaptationLaw::lyapunov(&model, DMatrix::identity(1, 1), 1.0).is_err());
    assert!(model.settling_time().is_err());
}

/// The learner's trajectory, cut into segments no shorter than the adaptive loop's transient,
/// defines one reference model per segment (here: the model's pole is the segment's PDP value).
/// After each switch the gains re-adapt; by the end of every segment the loop tracks the new
/// model again.
#[test]
fn a_switching_reference_is_tracked_on_every_segment_after_its_transient() {
    let end = 72.0;
    let times: Vec<f64> = (0..=720).map(|k| k as f64 * 0.1).collect();
    let pole = |t: f64| {
        if t < 18.0 {
            2.0
        } else if t < 36.0 {
            4.0
        } else if t < 54.0 {
            1.5
        } else {
            3.0
        }
    };
    let values: Vec<Vec<f64>> = times.iter().map(|&t| vec![pole(t)]).collect();
    // The transient of the adaptive loop (model settling plus re-adaptation of the gains) is
    // about 15 s here; segments must not be shorter.
    let transient = 15.0;
    let segments = piecewise_constant(&times, &values, transient, 0.1).unwrap();
    assert_eq!(segments.len(), 4);
    assert!(segments.iter().all(|s| s.end - s.start >= transient - 1e-9));

    let plant = LinearPlant::scalar(1.0, 0.5);
    let model = |a: f64| ReferenceModel::scalar(a, a);
    let mut sut = Mrac::new(
        plant,
        model(segments[0].pdps[0]),
        AdaptationLaw::scalar(40.0, 0.5),
    )
    .unwrap();
    let dt = 0.005;
    let mut current = 0;
    let mut early = vec![0.0f64; segments.len()];
    let mut late = vec![0.0f64; segments.len()];
    while sut.state.t < end {
        let t = sut.state.t;
        let index = segments.iter().rposition(|s| s.start <= t).unwrap();
        assert_eq!(segment_at(&segments, t), Some(&segments[index]));
        if index != current {
            current = index;
            sut.model = model(segments[index].pdps[0]);
        }
        sut.step(
            &DVector::from_element(
                1,
                Input::Square {
                    amplitude: 1.0,
                    period: 6.0,
                }
                .at(t),
            ),
            dt,
        )
        .unwrap();
        let e = (sut.state.s[0] - sut.state.sm[0]).abs();
        let segment = &segments[index];
        if t - segment.start < 3.0 {
            early[index] = early[index].max(e);
        }
        if segment.end - t < 3.0 {
            late[index] = late[index].max(e);
        }
    }
    for k in 0..segments.len() {
        assert!(
            late[k] < 0.05,
            "segment {k}: error {} in its last 3 s",
            late[k]
        );
        if k > 0 {
            assert!(
                late[k] < 0.5 * early[k],
                "segment {k}: no transient to recover from? {} vs {}",
                early[k],
                late[k]
            );
        }
    }
}

/// A plant only the controller's measurements see: `ẏ = −a y + b u` sampled every `dt` with the
/// control held (exact zero-order-hold discretisation).
fn sampled_plant(a: f64, b: f64, dt: f64) -> impl FnMut(f64, f64) -> f64 {
    let decay = (-a * dt).exp();
    move |y, u| decay * y + (1.0 - decay) * b / a * u
}

#[test]
fn the_measured_plant_controller_tracks_a_plant_whose_gains_it_does_not_know() {
    let (dt, half_period) = (0.01, 2000);
    let mut plant = sampled_plant(1.0, 3.0, dt);
    let model = ReferenceModel::scalar(2.0, 2.0);
    let mut sut = AdaptiveController::new(
        model,
        AdaptationLaw::scalar(4.0, 1.0),
        DVector::from_element(1, 0.0),
    )
    .unwrap();
    let (mut y, mut errors) = (0.0, Vec::new());
    for k in 0..10 * half_period {
        // A square wave keeps the reference exciting, so the gains go where they match.
        let r = if (k / half_period) % 2 == 0 {
            1.0
        } else {
            -0.5
        };
        let u = sut
            .update(
                &DVector::from_element(1, y),
                &DVector::from_element(1, r),
                dt,
            )
            .unwrap()[0];
        y = plant(y, u);
        errors.push((y - sut.sm[0]).abs());
    }
    let peak = |period: usize| {
        errors[period * half_period..(period + 1) * half_period]
            .iter()
            .cloned()
            .fold(0.0, f64::max)
    };
    assert!(
        peak(9) < 0.2 * peak(0),
        "peak tracking error {} in the first half-period, {} in the last",
        peak(0),
        peak(9)
    );
    for period in 0..10 {
        let settled = errors[(period + 1) * half_period - 1];
        assert!(
            settled < 1e-4,
            "half-period {period} ends {settled} off the model"
        );
    }
    // `u = Φ1 r − Φ2 y` makes the plant the model when `b Φ1 = bm` and `a + b Φ2 = am`; sampling
    // the plant every `dt` leaves the gains an O(dt) way off, their difference (the DC gain) exact.
    let (phi1, phi2) = (sut.phi1[(0, 0)], sut.phi2[(0, 0)]);
    assert!(
        (phi1 - 2.0 / 3.0).abs() < 0.03 && (phi2 - 1.0 / 3.0).abs() < 0.03,
        "Φ1 {phi1}, Φ2 {phi2}"
    );
    assert!(
        (phi1 - phi2 - 1.0 / 3.0).abs() < 1e-3,
        "DC gain Φ1 − Φ2 = {}",
        phi1 - phi2
    );
}

#[test]
fn the_measured_plant_controller_refuses_an_unstable_model_and_wrong_sizes() {
    let law = AdaptationLaw::scalar(1.0, 1.0);
    let unstable = AdaptiveController::new(
        ReferenceModel::scalar(-1.0, 1.0),
        law.clone(),
        DVector::from_element(1, 0.0),
    );
    assert!(unstable.is_err());
    let wrong = AdaptiveController::new(
        ReferenceModel::scalar(1.0, 1.0),
        law,
        DVector::from_element(2, 0.0),
    );
    assert!(wrong.is_err());
}

#[test]
fn a_step_refuses_vectors_of_the_wrong_length_nan_and_bad_intervals_and_keeps_its_state() {
    let mut sut = example_5_7(1.0);
    sut.step(&DVector::from_element(1, 1.0), 0.01).unwrap();
    let before = sut.state.clone();
    let message = |e: auc_controller::ControllerError| e.to_string();
    assert_eq!(
        message(sut.step(&DVector::from_element(2, 1.0), 0.01).unwrap_err()),
        "shape mismatch: the reference r has 2 entries, expected 1"
    );
    assert!(
        message(
            sut.step(&DVector::from_element(1, f64::NAN), 0.01)
                .unwrap_err()
        )
        .contains("the reference r[0] = NaN is not finite")
    );
    for dt in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        assert!(
            message(sut.step(&DVector::from_element(1, 1.0), dt).unwrap_err())
                .contains("must be a positive finite number"),
            "dt = {dt}"
        );
    }
    // A reference so large the state overflows: refused as divergence, the state kept.
    assert!(matches!(
        sut.step(&DVector::from_element(1, 1e308), 0.01),
        Err(auc_controller::ControllerError::Diverged(_))
    ));
    assert_eq!(sut.state, before, "refused steps leave the loop as it was");
}

#[test]
fn the_measured_plant_controller_refuses_vectors_of_the_wrong_length_and_nan() {
    let mut sut = AdaptiveController::new(
        ReferenceModel::scalar(1.0, 1.0),
        AdaptationLaw::scalar(1.0, 1.0),
        DVector::from_element(1, 0.0),
    )
    .unwrap();
    let one = DVector::from_element(1, 0.5);
    let u = sut.update(&one, &one, 0.05).unwrap();
    assert!(u[0].is_finite());
    let (phi1, phi2) = (sut.phi1.clone(), sut.phi2.clone());
    let two = DVector::from_element(2, 0.5);
    let nan = DVector::from_element(1, f64::NAN);
    let text =
        |r: Result<DVector<f64>, auc_controller::ControllerError>| r.unwrap_err().to_string();
    assert!(text(sut.update(&two, &one, 0.05)).contains("the measured state s has 2 entries"));
    assert!(text(sut.update(&one, &two, 0.05)).contains("the reference r has 2 entries"));
    assert!(text(sut.update(&nan, &one, 0.05)).contains("s[0] = NaN is not finite"));
    assert!(text(sut.update(&one, &nan, 0.05)).contains("r[0] = NaN is not finite"));
    assert!(text(sut.update(&one, &one, f64::NAN)).contains("dt = NaN"));
    assert_eq!(
        (sut.phi1, sut.phi2),
        (phi1, phi2),
        "refused updates change no gain"
    );
}
