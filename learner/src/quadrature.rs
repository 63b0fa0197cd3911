//! Gauss–Hermite quadrature for expectations under a standard normal, by Golub–Welsch.

use nalgebra::{DMatrix, SymmetricEigen};

/// Nodes and weights of the `n`-point rule for `E[f(z)]`, `z ~ N(0, 1)`: weights sum to 1.
pub fn gauss_hermite(n: usize) -> (Vec<f64>, Vec<f64>) {
    // Probabilists' Hermite polynomials: z He_k = He_{k+1} + k He_{k-1}.
    let jacobi = DMatrix::from_fn(n, n, |r, c| {
        if r + 1 == c || c + 1 == r {
            (r.max(c) as f64).sqrt()
        } else {
            0.0
        }
    });
    let eigen = SymmetricEigen::new(jacobi);
    let mut pairs: Vec<(f64, f64)> = (0..n)
        .map(|i| (eigen.eigenvalues[i], eigen.eigenvectors[(0, i)].powi(2)))
        .collect();
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
    pairs.into_iter().unzip()
}

/// The tensor-product rule in `q` dimensions: `n^q` nodes (row-major `n^q × q`) and weights.
pub fn gauss_hermite_product(n: usize, q: usize) -> (Vec<f64>, Vec<f64>) {
    let (nodes, weights) = gauss_hermite(n);
    let count = n.pow(q as u32);
    let mut points = Vec::with_capacity(count * q);
    let mut w = Vec::with_capacity(count);
    for k in 0..count {
        let mut rest = k;
        let mut weight = 1.0;
        for _ in 0..q {
            let i = rest % n;
            rest /= n;
            points.push(nodes[i]);
            weight *= weights[i];
        }
        w.push(weight);
    }
    (points, w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rule_integrates_low_moments_of_a_standard_normal_exactly() {
        let (z, w) = gauss_hermite(7);
        let moment = |k: i32| z.iter().zip(&w).map(|(z, w)| w * z.powi(k)).sum::<f64>();
        assert!((moment(0) - 1.0).abs() < 1e-12);
        assert!(moment(1).abs() < 1e-12);
        assert!((moment(2) - 1.0).abs() < 1e-12);
        assert!((moment(4) - 3.0).abs() < 1e-10);
        assert!((moment(6) - 15.0).abs() < 1e-9);
    }

    #[test]
    fn the_product_rule_has_n_to_the_q_points_whose_weights_sum_to_one() {
        let (points, w) = gauss_hermite_product(5, 2);
        assert_eq!(points.len(), 50);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }
}
