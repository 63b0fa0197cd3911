//! Plant dynamic parameters (PDPs): what a user asks to increase or decrease, as every crate
//! describes them — the simulator applies them, the controller acts on them, the learner
//! predicts them.

use serde::{Deserialize, Serialize};

/// One PDP: its name, allowed range, the value a run starts from, and the step one "increase"
/// or "decrease" moves it by.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PdpSpec {
    /// Its name, in the thesis's words.
    pub name: String,
    /// Smallest allowed value (may be −∞ for data of no domain).
    pub low: f64,
    /// Largest allowed value (may be +∞ for data of no domain).
    pub high: f64,
    /// The value a run starts from.
    pub default: f64,
    /// How far one "increase" or "decrease" moves the PDP from the run's value.
    pub step: f64,
    /// Whether only integers are meaningful (values are rounded).
    pub integer: bool,
    /// Unit, in words.
    pub unit: String,
}

impl PdpSpec {
    /// A PDP of a domain: a bounded range, and a step of a tenth of it.
    pub fn bounded(name: &str, (low, high): (f64, f64), default: f64, unit: &str) -> Self {
        Self {
            name: name.into(),
            low,
            high,
            default,
            step: (high - low) / 10.0,
            integer: false,
            unit: unit.into(),
        }
    }

    /// The same PDP, integer-valued.
    #[must_use]
    pub fn integer(mut self) -> Self {
        self.integer = true;
        self
    }

    /// An unnamed, unbounded PDP (`pdp{index}`) with a unit step, for data of no domain.
    pub fn unbounded(index: usize) -> Self {
        Self {
            name: format!("pdp{index}"),
            low: f64::NEG_INFINITY,
            high: f64::INFINITY,
            default: 0.0,
            step: 1.0,
            integer: false,
            unit: String::new(),
        }
    }
}

/// The value each PDP starts from.
pub fn defaults(specs: &[PdpSpec]) -> Vec<f64> {
    specs.iter().map(|p| p.default).collect()
}

/// Maps `a` in `[-1, 1]` (clamped) onto `[low, high]`: how every policy's action entry becomes
/// a PDP or an actuator's control.
pub fn from_unit(a: f64, (low, high): (f64, f64)) -> f64 {
    // Clamped again: rounding may step an ulp past an end.
    (low + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * (high - low)).clamp(low, high)
}

/// Maps an action in `[-1, 1]ⁿ` onto the PDP ranges about their defaults (clamped; integer PDPs
/// rounded): `0` is every PDP at its default, `+1` its high end, `−1` its low end, linear on
/// each side. How a baseline whose actions are PDPs starts out flying the defaults, as AUC does
/// (a policy whose mean action is near 0 flies near them).
pub fn action_about_defaults(action: &[f64], specs: &[PdpSpec]) -> Vec<f64> {
    action
        .iter()
        .zip(specs)
        .map(|(a, p)| {
            let a = a.clamp(-1.0, 1.0);
            let value = if a >= 0.0 {
                p.default + a * (p.high - p.default)
            } else {
                p.default + a * (p.default - p.low)
            };
            // Rounding may step an ulp past an end (1 − 1 · (1 − 0.1) = 0.09999999999999998),
            // which the plant refuses as out of range.
            let value = value.clamp(p.low, p.high);
            if p.integer { value.round() } else { value }
        })
        .collect()
}

/// The action [`action_about_defaults`] maps onto `pdps` (each clamped into its range): how a
/// policy whose actions are PDPs about the defaults flies given PDPs. A default at an end of its
/// range maps every value onto that end's action `0`.
pub fn action_for_pdps_about_defaults(pdps: &[f64], specs: &[PdpSpec]) -> Vec<f64> {
    pdps.iter()
        .zip(specs)
        .map(|(v, p)| {
            let v = v.clamp(p.low, p.high);
            let side = if v >= p.default {
                p.high - p.default
            } else {
                p.default - p.low
            };
            if side > 0.0 {
                (v - p.default) / side
            } else {
                0.0
            }
        })
        .collect()
}

/// Maps an action in `[-1, 1]ⁿ` onto the PDP ranges (clamped; integer PDPs rounded, as the
/// plant applies them): how a policy whose actions are PDPs sets them.
pub fn action_to_pdps(action: &[f64], specs: &[PdpSpec]) -> Vec<f64> {
    action
        .iter()
        .zip(specs)
        .map(|(a, p)| {
            let value = from_unit(*a, (p.low, p.high));
            if p.integer { value.round() } else { value }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ends_of_the_action_are_the_ends_of_the_range_to_the_bit() {
        // 1 − 1 · (1 − 0.1) is 0.09999999999999998 in floating point: a baseline's SAC acting
        // at −1 on the swarm's obstacle threshold was refused as below 0.1.
        let p = PdpSpec::bounded("T_OR", (0.1, 3.0), 1.0, "m");
        assert_eq!(
            action_about_defaults(&[-1.0], std::slice::from_ref(&p)),
            [0.1]
        );
        assert_eq!(
            action_about_defaults(&[1.0], std::slice::from_ref(&p)),
            [3.0]
        );
        for (low, high) in [(0.1, 3.0), (0.2, 4.0), (-1.3, 0.7), (1.0, 12.0)] {
            assert_eq!(from_unit(-1.0, (low, high)), low);
            assert_eq!(from_unit(1.0, (low, high)), high);
            for k in 0..=1000 {
                let v = from_unit(-1.0 + f64::from(k) / 500.0, (low, high));
                assert!((low..=high).contains(&v), "{v} outside [{low}, {high}]");
            }
        }
    }

    /// A continuous PDP whose default is off-centre, and an integer one.
    fn two_specs() -> [PdpSpec; 2] {
        [
            PdpSpec::bounded("a", (0.0, 10.0), 2.0, "m"),
            PdpSpec {
                integer: true,
                ..PdpSpec::bounded("n", (1.0, 9.0), 3.0, "")
            },
        ]
    }

    #[test]
    fn an_action_about_the_defaults_is_the_default_at_0_and_the_ends_at_1_either_side() {
        let specs = two_specs();
        assert_eq!(action_about_defaults(&[0.0, 0.0], &specs), vec![2.0, 3.0]);
        assert_eq!(action_about_defaults(&[1.0, 1.0], &specs), vec![10.0, 9.0]);
        assert_eq!(action_about_defaults(&[-1.0, -1.0], &specs), vec![0.0, 1.0]);
        // Linear on each side, clamped, integers rounded.
        assert_eq!(action_about_defaults(&[0.5, -0.5], &specs), vec![6.0, 2.0]);
        assert_eq!(action_about_defaults(&[-0.5, 0.3], &specs), vec![1.0, 5.0]);
        assert_eq!(action_about_defaults(&[7.0, -7.0], &specs), vec![10.0, 1.0]);
    }

    #[test]
    fn the_action_for_given_pdps_flies_them() {
        let specs = two_specs();
        for pdps in [[2.0, 3.0], [6.0, 2.0], [0.0, 9.0], [10.0, 1.0], [7.5, 6.0]] {
            let action = action_for_pdps_about_defaults(&pdps, &specs);
            assert!(
                action.iter().all(|a| (-1.0..=1.0).contains(a)),
                "{action:?}"
            );
            let flown = action_about_defaults(&action, &specs);
            assert!((flown[0] - pdps[0]).abs() < 1e-12, "{flown:?} for {pdps:?}");
            assert_eq!(flown[1], pdps[1]);
        }
        // Outside the range: its end.
        assert_eq!(
            action_for_pdps_about_defaults(&[-3.0, 20.0], &specs),
            vec![-1.0, 1.0]
        );
    }
}
