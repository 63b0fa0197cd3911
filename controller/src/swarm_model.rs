//! The drone swarm's linearised plant (thesis eq. 3.5, `Ṡ = −A S + B u`, `A = f(T_OR, T_CA, T_CR)`).
//!
//! Each threshold PDP sets the equilibrium of one geometric quantity of the swarm, and the
//! potential field around that equilibrium sets how fast the swarm returns to it. Near each
//! threshold (and where that field dominates), with the fields of `sim::swarm`:
//!
//! * **CAF**: a drone at distance `r > T_CA` from its local centroid moves towards it at
//!   `k_ca (r − T_CA)`, so `ṙ = −k_ca (r − T_CA)`: rate `a_CA = k_ca`.
//! * **CRF**: two neighbours at distance `d < T_CR` each move away at
//!   `k_cr (e^{−d/ℓ_c} − e^{−T_CR/ℓ_c})`, so `ḋ ≈ 2 (k_cr/ℓ_c) e^{−T_CR/ℓ_c} (T_CR − d)`:
//!   rate `a_CR = 2 (k_cr/ℓ_c) e^{−T_CR/ℓ_c}`.
//! * **ORF**: a drone at clearance `c < T_OR` from an obstacle moves away at
//!   `k_obs (e^{−c/ℓ_o} − e^{−T_OR/ℓ_o})`, so `ċ ≈ (k_obs/ℓ_o) e^{−T_OR/ℓ_o} (T_OR − c)`:
//!   rate `a_OR = (k_obs/ℓ_o) e^{−T_OR/ℓ_o}`.
//!
//! Stacking the three quantities as `S` and the thresholds as `u` gives `Ṡ = −A S + A u` with
//! `A = diag(a_CA, a_CR, a_OR)` — the rates depend on the thresholds themselves, as the thesis
//! says. The reference model of a schedule segment uses `A` at the segment's reference PDPs
//! (the swarm's own speed there); the plant's actual `A` and gain (the fields interact, the goal
//! attraction compresses the swarm) are what the adaptive law does not need to know.

use auc_domains::drone_swarm as swarm;
use nalgebra::{DMatrix, DVector};

use crate::mrac::ReferenceModel;

/// One threshold PDP of the swarm and the geometric quantity it sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// `T_CA`: distance of each drone to its local centroid.
    CentroidAttraction,
    /// `T_CR`: spacing between neighbouring drones.
    CentroidRepulsion,
    /// `T_OR`: clearance to the nearest obstacle.
    ObstacleRepulsion,
}

impl Channel {
    /// The channel's threshold: its index in the swarm's PDP vector (and in the `[T_CA, T_CR,
    /// T_OR]` arrays here, which are that vector's first three entries).
    pub fn pdp(self) -> usize {
        match self {
            Self::CentroidAttraction => swarm::ATTRACTIVE_CENTROID,
            Self::CentroidRepulsion => swarm::REPULSIVE_CENTROID,
            Self::ObstacleRepulsion => swarm::REPULSIVE_OBSTACLE,
        }
    }
}

/// The gains and length scales of the potential fields that the rates depend on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldSlopes {
    /// Centroid attraction gain `k_ca` (1/s).
    pub centroid_attraction: f64,
    /// Centroid repulsion gain `k_cr` (m/s).
    pub centroid_repulsion: f64,
    /// Centroid repulsion length `ℓ_c` (m).
    pub centroid_length: f64,
    /// Obstacle repulsion gain `k_obs` (m/s).
    pub obstacle: f64,
    /// Obstacle repulsion length `ℓ_o` (m).
    pub obstacle_length: f64,
}

impl FieldSlopes {
    /// `(a_CA, a_CR, a_OR)` at thresholds `[T_CA, T_CR, T_OR]` (`a_CA` is the same at every
    /// `T_CA`: the attraction is linear).
    pub fn rates(&self, thresholds: [f64; 3]) -> [f64; 3] {
        let [_, t_cr, t_or] = thresholds;
        [
            self.centroid_attraction,
            2.0 * self.centroid_repulsion / self.centroid_length
                * (-t_cr / self.centroid_length).exp(),
            self.obstacle / self.obstacle_length * (-t_or / self.obstacle_length).exp(),
        ]
    }

    /// The linearised plant's `A` at the thresholds.
    pub fn a(&self, thresholds: [f64; 3]) -> DMatrix<f64> {
        DMatrix::from_diagonal(&DVector::from_row_slice(&self.rates(thresholds)))
    }

    /// The reference model of one threshold channel at its reference value: `ẏm = −a ym + a r`
    /// (unit gain, the swarm's own rate there).
    pub fn reference_model(&self, channel: Channel, thresholds: [f64; 3]) -> ReferenceModel {
        let a = self.rates(thresholds)[channel.pdp()];
        ReferenceModel::scalar(a, a)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SLOPES: FieldSlopes = FieldSlopes {
        centroid_attraction: 0.8,
        centroid_repulsion: 2.0,
        centroid_length: 0.5,
        obstacle: 3.0,
        obstacle_length: 0.25,
    };

    #[test]
    fn repulsion_rates_are_the_slopes_of_the_fields_at_their_thresholds() {
        // Finite-difference slope of the CRF pair velocity 2 k (e^{-d/l} - e^{-T/l}) at d = T.
        let (t, h) = (0.9, 1e-6);
        let pair =
            |d: f64| 2.0 * SLOPES.centroid_repulsion * ((-d / 0.5f64).exp() - (-t / 0.5f64).exp());
        let slope = -(pair(t + h) - pair(t - h)) / (2.0 * h);
        let rates = SLOPES.rates([0.3, t, 0.2]);
        assert!((rates[1] - slope).abs() < 1e-6, "{} vs {slope}", rates[1]);
        let obstacle = |c: f64| SLOPES.obstacle * ((-c / 0.25f64).exp() - (-0.2f64 / 0.25).exp());
        let slope = -(obstacle(0.2 + h) - obstacle(0.2 - h)) / (2.0 * h);
        assert!((rates[2] - slope).abs() < 1e-6);
        assert_eq!(rates[0], 0.8);
        // A larger threshold puts the equilibrium where the field is flatter: a slower swarm.
        assert!(SLOPES.rates([0.3, 1.2, 0.2])[1] < rates[1]);
        assert_eq!(SLOPES.a([0.3, t, 0.2])[(1, 1)], rates[1]);
    }

    #[test]
    fn a_channels_reference_model_has_unit_gain_at_the_swarms_rate() {
        let model = SLOPES.reference_model(Channel::CentroidRepulsion, [0.3, 0.9, 0.2]);
        let a = SLOPES.rates([0.3, 0.9, 0.2])[1];
        assert_eq!(model.a[(0, 0)], a);
        assert_eq!(model.b[(0, 0)], a);
    }
}
