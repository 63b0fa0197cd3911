//! The few pieces of NumPy that dm_control's reset distributions and observations go through,
//! reproduced to the bit.
//!
//! * [`RandomState`]: NumPy's legacy `numpy.random.RandomState` (MT19937 seeded with
//!   `init_genrand`, 53-bit doubles from two 32-bit draws, the polar Box–Muller `randn` that
//!   caches its second value). dm_control builds one from the task's integer seed.
//! * [`norm`]: `np.linalg.norm` of a short vector, which NumPy computes as `sqrt(x·x)` with
//!   OpenBLAS's `ddot`; that kernel accumulates with fused multiply-adds in order.
//! * [`asinh`]: the C library's `asinh` (NumPy's `arcsinh` in its baseline dispatch); Rust's own
//!   `f64::asinh` is a different approximation.

/// NumPy's legacy `RandomState` (MT19937).
#[derive(Debug, Clone)]
pub struct RandomState {
    mt: [u32; N],
    index: usize,
    cached_gauss: Option<f64>,
}

const N: usize = 624;
const M: usize = 397;

impl RandomState {
    /// `numpy.random.RandomState(seed)` for an integer seed in `[0, 2**32 - 1]`.
    pub fn new(seed: u32) -> Self {
        let mut mt = [0u32; N];
        mt[0] = seed;
        for i in 1..N {
            let prev = mt[i - 1];
            mt[i] = 1_812_433_253u32
                .wrapping_mul(prev ^ (prev >> 30))
                .wrapping_add(i as u32);
        }
        Self {
            mt,
            index: N,
            cached_gauss: None,
        }
    }

    fn twist(&mut self) {
        for i in 0..N {
            let y = (self.mt[i] & 0x8000_0000) | (self.mt[(i + 1) % N] & 0x7fff_ffff);
            let mut next = self.mt[(i + M) % N] ^ (y >> 1);
            if y & 1 != 0 {
                next ^= 0x9908_b0df;
            }
            self.mt[i] = next;
        }
        self.index = 0;
    }

    /// `RandomState(seed)` for a seed given as `u64`, refused unless it fits NumPy's range.
    ///
    /// # Errors
    /// [`crate::SimError::SeedOutOfRange`] for a seed above `2**32 - 1`.
    pub fn from_seed(seed: u64) -> Result<Self, crate::SimError> {
        u32::try_from(seed)
            .map(Self::new)
            .map_err(|_| crate::SimError::SeedOutOfRange {
                seed,
                reason: "NumPy's RandomState takes seeds in [0, 2**32 - 1]",
            })
    }

    /// The next raw 32-bit output (tempered).
    pub fn next_u32(&mut self) -> u32 {
        if self.index >= N {
            self.twist();
        }
        let mut y = self.mt[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// `random_sample()`: a double in `[0, 1)` from two draws (27 + 26 bits).
    pub fn random_sample(&mut self) -> f64 {
        let a = f64::from(self.next_u32() >> 5);
        let b = f64::from(self.next_u32() >> 6);
        (a * 67_108_864.0 + b) / 9_007_199_254_740_992.0
    }

    /// `uniform(low, high)`: `low + (high - low) * random_sample()`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        let range = high - low;
        low + range * self.random_sample()
    }

    /// `randn()` / `standard_normal()` of the legacy generator: polar Box–Muller, the second
    /// value of each pair kept for the next call.
    pub fn standard_normal(&mut self) -> f64 {
        if let Some(cached) = self.cached_gauss.take() {
            return cached;
        }
        loop {
            let x1 = 2.0 * self.random_sample() - 1.0;
            let x2 = 2.0 * self.random_sample() - 1.0;
            let r2 = x1 * x1 + x2 * x2;
            if r2 < 1.0 && r2 != 0.0 {
                let f = (-2.0 * r2.ln() / r2).sqrt();
                self.cached_gauss = Some(f * x1);
                return f * x2;
            }
        }
    }
}

/// `np.linalg.norm(x)` for a vector, as NumPy computes it with OpenBLAS: the dot product
/// accumulated with fused multiply-adds from the first element on, then a square root.
pub fn norm(x: &[f64]) -> f64 {
    let Some((first, rest)) = x.split_first() else {
        return 0.0;
    };
    rest.iter()
        .fold(first * first, |acc, v| v.mul_add(*v, acc))
        .sqrt()
}

unsafe extern "C" {
    /// The C library's inverse hyperbolic sine.
    #[link_name = "asinh"]
    safe fn libm_asinh(x: f64) -> f64;
}

/// The C library's `asinh`, which NumPy's `arcsinh` calls in its baseline dispatch.
pub fn asinh(x: f64) -> f64 {
    libm_asinh(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values printed by NumPy 2.4.6.
    #[test]
    fn raw_draws_match_mt19937_seeded_with_init_genrand() {
        let mut sut = RandomState::new(42);
        assert_eq!(
            [sut.next_u32(), sut.next_u32(), sut.next_u32()],
            [1_608_637_542, 3_421_126_067, 4_083_286_876]
        );
    }

    #[test]
    fn random_sample_matches_numpy_to_the_bit() {
        let mut sut = RandomState::new(42);
        assert_eq!(sut.random_sample(), 0.374_540_118_847_362_5);
        assert_eq!(sut.random_sample(), 0.950_714_306_409_916_2);
    }

    #[test]
    fn uniform_matches_numpy_to_the_bit() {
        let mut sut = RandomState::new(7);
        assert_eq!(
            sut.uniform(-std::f64::consts::PI, std::f64::consts::PI),
            -2.662_133_530_979_337_2
        );
        assert_eq!(sut.uniform(-1.0, 2.5), 1.729_715_772_840_401_1);
    }

    #[test]
    fn standard_normal_matches_numpy_randn_including_the_cached_second_value() {
        let mut sut = RandomState::new(3);
        let got: Vec<f64> = (0..5).map(|_| sut.standard_normal()).collect();
        assert_eq!(
            got,
            [
                1.788_628_473_430_318_6,
                0.436_509_850_511_989_43,
                0.096_497_468_072_008_62,
                -1.863_492_703_364_490_8,
                -0.277_388_202_514_399_05
            ]
        );
    }

    #[test]
    fn norm_of_a_vector_is_the_fused_dot_product_root() {
        assert_eq!(norm(&[3.0, 4.0]), 5.0);
        assert_eq!(norm(&[]), 0.0);
    }

    #[test]
    fn asinh_is_the_c_library_function() {
        assert_eq!(asinh(0.0), 0.0);
        assert!((asinh(1.0) - 0.881_373_587_019_543).abs() < 1e-15);
    }
}
