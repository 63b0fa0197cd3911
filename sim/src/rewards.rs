//! dm_control's `rewards.tolerance`, for the two sigmoids our tasks use.

/// The sigmoid of a tolerance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sigmoid {
    /// `exp(-0.5 (d·scale)²)` with `scale = sqrt(-2 ln(value_at_margin))`.
    Gaussian,
    /// `1 - d·scale` while `|d·scale| < 1`, else 0, with `scale = 1 - value_at_margin`.
    Linear,
}

/// dm_control's default `value_at_margin`.
pub const DEFAULT_VALUE_AT_MARGIN: f64 = 0.1;

/// `rewards.tolerance(x, bounds=(lower, upper), margin, sigmoid, value_at_margin)`: 1 inside the
/// bounds, falling off with the distance to the nearest bound outside them.
///
/// The arithmetic is dm_control's, operation for operation, so the result is the same double.
pub fn tolerance(
    x: f64,
    (lower, upper): (f64, f64),
    margin: f64,
    sigmoid: Sigmoid,
    value_at_margin: f64,
) -> f64 {
    let in_bounds = lower <= x && x <= upper;
    if margin == 0.0 {
        return if in_bounds { 1.0 } else { 0.0 };
    }
    if in_bounds {
        return 1.0;
    }
    let d = if x < lower { lower - x } else { x - upper } / margin;
    match sigmoid {
        Sigmoid::Gaussian => {
            let scale = (-2.0 * value_at_margin.ln()).sqrt();
            let scaled = d * scale;
            (-0.5 * (scaled * scaled)).exp()
        }
        Sigmoid::Linear => {
            let scale = 1.0 - value_at_margin;
            let scaled = d * scale;
            if scaled.abs() < 1.0 {
                1.0 - scaled
            } else {
                0.0
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inside_the_bounds_the_tolerance_is_one() {
        assert_eq!(
            tolerance(1.5, (1.2, f64::INFINITY), 0.6, Sigmoid::Gaussian, 0.1),
            1.0
        );
    }

    #[test]
    fn at_the_margin_the_tolerance_is_the_value_at_margin() {
        let g = tolerance(0.6, (1.2, f64::INFINITY), 0.6, Sigmoid::Gaussian, 0.1);
        assert!((g - 0.1).abs() < 1e-12, "{g}");
        let l = tolerance(0.5, (1.0, f64::INFINITY), 0.5, Sigmoid::Linear, 0.5);
        assert_eq!(l, 0.5);
    }

    #[test]
    fn a_linear_tolerance_reaches_zero_beyond_its_margin() {
        assert_eq!(
            tolerance(-30.0, (10.0, f64::INFINITY), 10.0, Sigmoid::Linear, 0.0),
            0.0
        );
    }
}
