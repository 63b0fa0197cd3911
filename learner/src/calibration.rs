//! The predicted band, calibrated on the answers themselves.
//!
//! On the closed loop the model's 95 % band is far too narrow: measured on Table 5.1's runs, the
//! user's target lies inside the last reference's band at 29–58 % of the judged moments, and
//! the band would have to be 4–7 times as wide to hold 90 % of it. Each answer is a held-out
//! test of the band: before the learner takes it in, the model predicted a mean `μ` and a
//! standard deviation `σ` at its moment, and the answer says where the target lay against the
//! value applied then (above, below, or within `keep_within` of it). Under a band scaled by `κ`
//! the truthful answer has probability `Φ((μ − a − w) / κσ)` ("increase"), `Φ((a − w − μ) /
//! κσ)` ("decrease") or the rest ("keep"), `w` the keep half-width; a given value `v` has the
//! density of `N(μ, κ²σ²)`; with the mistake rate `ε` each answer is `(1 − ε) p + ε / 3`. The
//! band is scaled by the `κ ∈ [1, max_scale]` under which the answers so far are likeliest (a
//! grid search; the smallest on ties) — a recalibration by held-out likelihood, as Kuleshov et
//! al. (2018) recalibrate a regressor's intervals on held-out data. Only the band moves: the
//! mean, and so the reference flown, is the model's.

use candle_core::cpu::erf::erfc_f64;

use crate::BandCalibration;

/// What the model said at an answer's moment before it took the answer in, and the answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldOut {
    /// The answer.
    pub answer: Answer,
    /// The predicted mean there (PDP units).
    pub mean: f64,
    /// The predicted standard deviation there (PDP units, > 0).
    pub sd: f64,
    /// The keep half-width (PDP units): `keep_within` of the PDP's range.
    pub keep: f64,
}

/// What one answer said about one PDP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answer {
    /// The target lay above this applied value.
    Above(f64),
    /// Below it.
    Below(f64),
    /// Near it.
    Near(f64),
    /// The target is this value.
    Value(f64),
}

/// Standard normal distribution function.
fn phi(x: f64) -> f64 {
    0.5 * erfc_f64(-x * std::f64::consts::FRAC_1_SQRT_2)
}

/// The log-likelihood of `answers` under the band scaled by `scale`.
pub fn log_likelihood(answers: &[HeldOut], scale: f64, mistake: f64) -> f64 {
    answers
        .iter()
        .map(|h| {
            let sd = scale * h.sd;
            let p = match h.answer {
                Answer::Above(a) => phi((h.mean - a - h.keep) / sd),
                Answer::Below(a) => phi((a - h.keep - h.mean) / sd),
                Answer::Near(a) => {
                    phi((a + h.keep - h.mean) / sd) - phi((a - h.keep - h.mean) / sd)
                }
                Answer::Value(v) => {
                    let z = (v - h.mean) / sd;
                    // A density: it and the probabilities above move κ alike for one answer.
                    return ((1.0 - mistake) * (-0.5 * z * z).exp()
                        / (sd * (2.0 * std::f64::consts::PI).sqrt())
                        + mistake / 3.0)
                        .ln();
                }
            };
            ((1.0 - mistake) * p.max(0.0) + mistake / 3.0).ln()
        })
        .sum()
}

/// Grid points of the scale between 1 and `max_scale`, log-spaced.
const GRID: usize = 64;

/// The band's scale: 1 with fewer than `min_answers` answers, else the scale in `[1,
/// max_scale]` under which they are likeliest (the smallest of equals).
pub fn band_scale(answers: &[HeldOut], settings: &BandCalibration) -> f64 {
    if answers.len() < settings.min_answers.max(1) || settings.max_scale <= 1.0 {
        return 1.0;
    }
    let top = settings.max_scale.ln();
    let mut best = (f64::NEG_INFINITY, 1.0);
    for k in 0..GRID {
        let scale = (top * k as f64 / (GRID - 1) as f64).exp();
        let ll = log_likelihood(answers, scale, settings.mistake);
        if ll > best.0 {
            best = (ll, scale);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> BandCalibration {
        BandCalibration {
            min_answers: 4,
            ..BandCalibration::default()
        }
    }

    /// `near` "keep"s and `above` "increase"s, each about the value the model predicted (as
    /// on the closed loop, where the reference flown is the model's mean), the model saying σ =
    /// 0.1 there and the user keeping within 0.03.
    fn answers(near: usize, above: usize) -> Vec<HeldOut> {
        let at = |answer| HeldOut {
            answer,
            mean: 0.0,
            sd: 0.1,
            keep: 0.03,
        };
        let mut out = vec![at(Answer::Near(0.0)); near];
        out.extend(vec![at(Answer::Above(0.0)); above]);
        out
    }

    #[test]
    fn the_fewer_answers_say_keep_the_wider_the_band_and_all_keeps_leave_it() {
        // The model's band puts 24 % of the target within the keep width; more keeps than
        // that would call for a narrower band, and it is never narrowed.
        assert_eq!(band_scale(&answers(20, 0), &settings()), 1.0);
        assert_eq!(band_scale(&answers(10, 10), &settings()), 1.0);
        // Fewer keeps, a wider band.
        let few = band_scale(&answers(2, 18), &settings());
        let fewer = band_scale(&answers(1, 19), &settings());
        assert!(few > 1.0 && fewer > few, "{few}, {fewer}");
        // With no keep at all nothing bounds it: the widest allowed.
        assert_eq!(
            band_scale(&answers(0, 20), &settings()),
            20.0_f64.ln().exp()
        );
        // Too few answers: the model's band.
        assert_eq!(band_scale(&answers(0, 3), &settings()), 1.0);
    }

    #[test]
    fn a_given_value_far_from_the_mean_widens_the_band_and_one_at_it_does_not() {
        let at = |v: f64| HeldOut {
            answer: Answer::Value(v),
            mean: 0.0,
            sd: 0.1,
            keep: 0.03,
        };
        assert_eq!(band_scale(&[at(0.0); 6], &settings()), 1.0);
        let scale = band_scale(&[at(0.5); 6], &settings());
        assert!((4.0..6.0).contains(&scale), "{scale}");
    }
}
