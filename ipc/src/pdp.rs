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

/// Maps an action in `[-1, 1]ⁿ` onto the PDP ranges (clamped; integer PDPs rounded, as the
/// plant applies them): how a policy whose actions are PDPs sets them.
pub fn action_to_pdps(action: &[f64], specs: &[PdpSpec]) -> Vec<f64> {
    action
        .iter()
        .zip(specs)
        .map(|(a, p)| {
            let value = p.low + (a.clamp(-1.0, 1.0) + 1.0) * 0.5 * (p.high - p.low);
            if p.integer { value.round() } else { value }
        })
        .collect()
}

/// The drone swarm's PDPs, by index in every PDP vector.
pub mod swarm {
    use super::PdpSpec;

    /// Attractive centroid threshold `T_CA` (m).
    pub const ATTRACTIVE_CENTROID: usize = 0;
    /// Repulsive centroid threshold `T_CR` (m).
    pub const REPULSIVE_CENTROID: usize = 1;
    /// Repulsive obstacle threshold `T_OR` (m).
    pub const REPULSIVE_OBSTACLE: usize = 2;
    /// Local cluster size (drones per local cluster, the drone included; an integer).
    pub const CLUSTER_SIZE: usize = 3;
    /// How many there are.
    pub const COUNT: usize = 4;

    /// The PDPs of a swarm of `n_drones` drones, in index order.
    pub fn specs(n_drones: usize) -> Vec<PdpSpec> {
        let n = n_drones as f64;
        vec![
            PdpSpec::bounded("attractive centroid threshold", (0.2, 4.0), 1.2, "m"),
            PdpSpec::bounded("repulsive centroid threshold", (0.1, 2.0), 0.7, "m"),
            PdpSpec::bounded("repulsive obstacle threshold", (0.1, 3.0), 1.0, "m"),
            PdpSpec::bounded("local cluster size", (1.0, n), 4.0_f64.min(n), "drones").integer(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn actions_map_onto_the_pdp_ranges_with_integer_pdps_rounded() {
        let specs = swarm::specs(12);
        let low = action_to_pdps(&[-1.0; 4], &specs);
        let high = action_to_pdps(&[1.0; 4], &specs);
        for ((l, h), spec) in low.iter().zip(&high).zip(&specs) {
            assert_eq!((*l, *h), (spec.low, spec.high), "{}", spec.name);
        }
        // Out-of-range actions are clamped; the cluster size lands on a whole drone count.
        assert_eq!(
            action_to_pdps(&[5.0, -5.0, 0.0, 0.1], &specs)[..2],
            [4.0, 0.1]
        );
        let cluster = action_to_pdps(&[0.0, 0.0, 0.0, 0.1], &specs)[3];
        assert_eq!(cluster, cluster.round());
        assert_eq!(cluster, (1.0 + 1.1 * 0.5 * 11.0_f64).round());
    }

    #[test]
    fn the_swarms_pdps_are_named_in_index_order_with_a_tenth_of_the_range_as_step() {
        let sut = swarm::specs(3);
        assert_eq!(sut.len(), swarm::COUNT);
        assert_eq!(
            sut[swarm::REPULSIVE_OBSTACLE].name,
            "repulsive obstacle threshold"
        );
        assert_eq!(sut[swarm::CLUSTER_SIZE].high, 3.0);
        assert_eq!(sut[swarm::CLUSTER_SIZE].default, 3.0);
        assert!(sut[swarm::CLUSTER_SIZE].integer);
        assert!((sut[swarm::REPULSIVE_CENTROID].step - 0.19).abs() < 1e-15);
        assert_eq!(defaults(&sut), [1.2, 0.7, 1.0, 3.0]);
    }
}
