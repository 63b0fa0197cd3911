//! The potential-field drone swarm: its four PDPs (thresholds of eq. 3.2–3.4 and the local
//! cluster size), applied as the plant's action and judged as applied, from the first moment.

use auc_ipc::PdpSpec;

use crate::{Definition, Physics, Watches, Wish};

/// Attractive centroid threshold `T_CA` (m), by index in every PDP vector.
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

/// The user's wishes, in PDP order, as fractions of each range: caution (`z₁`) tightens the
/// swarm's attraction threshold and widens its obstacle threshold; the second mood (`z₂`) moves
/// the spacing and the cluster size together.
pub fn wish(specs: &[PdpSpec]) -> Vec<Wish> {
    let band = |spec: &PdpSpec, from: f64, to: f64| {
        let span = spec.high - spec.low;
        (spec.low + from * span, spec.low + to * span)
    };
    let mix = [(-0.8, 0.0), (-0.3, 0.5), (0.8, 0.0), (0.0, 0.8)];
    let bands = [(0.1, 0.5), (0.15, 0.5), (0.1, 0.45), (0.15, 0.6)];
    specs
        .iter()
        .zip(mix.iter().zip(bands))
        .map(|(spec, (&(mood1, mood2), (from, to)))| Wish {
            band: band(spec, from, to),
            mood1,
            mood2,
        })
        .collect()
}

/// Its name.
pub const NAME: &str = "drone-swarm";

/// The drone-swarm domain.
pub static DEFINITION: Definition = Definition {
    name: NAME,
    physics: Physics::Swarm,
    symbols: &["T_CA", "T_CR", "T_OR", "N"],
    pdps: specs,
    watches: Watches::Applied,
    settle: 0.0,
    // The user judges the PDPs as applied, at once.
    answer_delay: 0.0,
    commands: None,
    wish,
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_swarms_pdps_are_named_in_index_order_with_a_tenth_of_the_range_as_step() {
        let sut = specs(3);
        assert_eq!(sut.len(), COUNT);
        assert_eq!(sut[REPULSIVE_OBSTACLE].name, "repulsive obstacle threshold");
        assert_eq!(sut[CLUSTER_SIZE].high, 3.0);
        assert_eq!(sut[CLUSTER_SIZE].default, 3.0);
        assert!(sut[CLUSTER_SIZE].integer);
        assert!((sut[REPULSIVE_CENTROID].step - 0.19).abs() < 1e-15);
        assert_eq!(auc_ipc::pdp::defaults(&sut), [1.2, 0.7, 1.0, 3.0]);
    }

    #[test]
    fn actions_map_onto_the_pdp_ranges_with_integer_pdps_rounded() {
        use auc_ipc::pdp::action_to_pdps;
        let specs = specs(12);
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
}
