//! Seeded initialisation.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// One linear layer's parameters as PyTorch's `nn.Linear` draws them: `(fan_in + 1) · fan_out`
/// values uniform in `±1/√fan_in`, the weights `[fan_in, fan_out]` row-major first and the
/// biases `[fan_out]` last — one draw sequence, so a network built from it is fixed by the
/// generator's seed.
pub fn linear(rng: &mut ChaCha8Rng, fan_in: usize, fan_out: usize) -> Vec<f32> {
    let bound = 1.0 / (fan_in as f32).sqrt();
    (0..(fan_in + 1) * fan_out)
        .map(|_| rng.random_range(-bound..bound))
        .collect()
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn a_layer_is_fixed_by_the_seed_and_within_its_bound() {
        let draw = |seed| linear(&mut ChaCha8Rng::seed_from_u64(seed), 16, 3);
        let (a, b, c) = (draw(1), draw(1), draw(2));
        assert_eq!(a.len(), 17 * 3);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|v| v.abs() < 0.25), "±1/√16");
    }
}
