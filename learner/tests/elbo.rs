//! The ELBO against dense, written-out computations: on a tiny problem term by term, and with
//! every PDP observed at known inputs, against Titsias's sparse GP regression bound.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::f64::consts::PI;

use auc_learner::{Gplvm, GplvmConfig, PdpSpace, Sample};
use nalgebra::{DMatrix, DVector};

fn se(a: &[f64], b: &[f64], log_ls: &[f64], log_var: f64) -> f64 {
    let r2: f64 = a
        .iter()
        .zip(b)
        .zip(log_ls)
        .map(|((x, y), l)| ((x - y) / l.exp()).powi(2))
        .sum();
    log_var.exp() * (-0.5 * r2).exp()
}

fn lower(raw: &[f64], log_diag: &[f64], m: usize) -> DMatrix<f64> {
    DMatrix::from_fn(m, m, |r, c| match r.cmp(&c) {
        std::cmp::Ordering::Greater => raw[r * m + c],
        std::cmp::Ordering::Equal => log_diag[r].exp(),
        std::cmp::Ordering::Less => 0.0,
    })
}

fn tiny_samples() -> Vec<Sample> {
    let entry = |t: f64, pairs: &[(usize, f64)]| {
        Sample::new(t, pairs.iter().copied().collect::<BTreeMap<_, _>>())
    };
    vec![
        entry(1.0, &[(0, 0.5), (1, -0.2)]),
        entry(4.0, &[(1, 0.9)]),
        entry(8.0, &[(0, -1.0)]),
    ]
}

/// One kernel for all PDPs: shared lengthscales and one signal variance.
#[test]
fn the_elbo_of_a_tiny_problem_equals_a_dense_written_out_computation() {
    assert_tiny_elbo_is_dense(GplvmConfig {
        lengthscale_per_pdp: false,
        lengthscale_spread: 0.0,
        signal_per_pdp: false,
        ..GplvmConfig::default()
    });
}

/// With a kernel per PDP (the default), each PDP's GP has its own lengthscales and signal
/// variance in the dense computation, and the lengthscales' hyperprior is a Gaussian on their
/// logs around their mean, counted in the KL terms.
#[test]
fn with_a_kernel_per_pdp_the_elbo_equals_the_dense_computation_and_its_hyperprior() {
    for (spread, signal_per_pdp) in [(0.0, false), (0.3, false), (0.3, true)] {
        assert_tiny_elbo_is_dense(GplvmConfig {
            lengthscale_per_pdp: true,
            lengthscale_spread: spread,
            signal_per_pdp,
            ..GplvmConfig::default()
        });
    }
}

fn assert_tiny_elbo_is_dense(base: GplvmConfig) {
    let space = PdpSpace::unbounded(2, 10.0);
    let config = GplvmConfig {
        latent_dims: 1,
        inducing: 2,
        ..base
    };
    let mut sut = Gplvm::new(&space, &tiny_samples(), config.clone()).unwrap();
    // Non-trivial parameters everywhere.
    let mut p = sut.params().unwrap();
    p.mu = vec![0.3, -0.4, 1.1];
    p.log_s = vec![-1.0, -2.0, -0.5];
    p.log_time_lengthscale = (0.3f64).ln();
    p.z = vec![-0.5, 0.8];
    p.q_mu = vec![0.2, -0.1, 0.4, 0.7];
    p.q_sqrt_raw = vec![0.0, 0.0, 0.3, 0.0, 0.0, 0.0, -0.2, 0.0];
    p.q_sqrt_log_diag = vec![-0.3, -0.6, -0.1, -0.9];
    p.log_lengthscales = if config.lengthscale_per_pdp {
        vec![(0.9f64).ln(), (1.7f64).ln()]
    } else {
        vec![(0.9f64).ln()]
    };
    p.log_variance = (1.3f64).ln();
    p.log_noise = vec![(0.05f64).ln(), (0.2f64).ln()];
    if config.signal_per_pdp {
        p.log_output_scales = vec![(0.6f64).ln(), (2.5f64).ln()];
    }
    sut.set_params(&p).unwrap();
    let eps = [0.4, -1.2, 0.7];
    let got = sut.elbo_terms(&[0, 1, 2], &eps).unwrap();

    // Dense.
    let data = sut.data().clone();
    let (n, dims, m, q) = (3, 2, 2, 1);
    let x: Vec<f64> = (0..n)
        .map(|i| p.mu[i] + (0.5 * p.log_s[i]).exp() * eps[i])
        .collect();
    let log_ls = |d: usize| {
        if config.lengthscale_per_pdp {
            &p.log_lengthscales[d * q..(d + 1) * q]
        } else {
            &p.log_lengthscales[..]
        }
    };
    let mut expected_ll = 0.0;
    for i in 0..n {
        for d in 0..dims {
            if data.mask[i * dims + d] == 0.0 {
                continue;
            }
            let kzz = DMatrix::from_fn(m, m, |r, c| {
                se(&p.z[r..=r], &p.z[c..=c], log_ls(d), p.log_variance)
                    + if r == c { config.jitter } else { 0.0 }
            });
            let lz = kzz.cholesky().unwrap().l();
            let kzx = DVector::from_fn(m, |r, _| {
                se(&p.z[r..=r], &x[i..=i], log_ls(d), p.log_variance)
            });
            let a = lz.solve_lower_triangular(&kzx).unwrap();
            let m_d = DVector::from_column_slice(&p.q_mu[d * m..(d + 1) * m]);
            let l_d = lower(
                &p.q_sqrt_raw[d * m * m..(d + 1) * m * m],
                &p.q_sqrt_log_diag[d * m..(d + 1) * m],
                m,
            );
            // A PDP's own signal variance scales its GP: the mean by its square root.
            let scale = p.log_output_scales.get(d).map_or(1.0, |v| v.exp());
            let mean = scale.sqrt() * a.dot(&m_d);
            let var =
                scale * (p.log_variance.exp() - a.dot(&a) + (l_d.transpose() * &a).norm_squared());
            let eta = p.log_noise[d].exp();
            let y = data.y[i * dims + d];
            expected_ll += -0.5 * (2.0 * PI * eta).ln() - ((y - mean).powi(2) + var) / (2.0 * eta);
        }
    }
    let mut kl_u = 0.0;
    for d in 0..dims {
        let m_d = DVector::from_column_slice(&p.q_mu[d * m..(d + 1) * m]);
        let l_d = lower(
            &p.q_sqrt_raw[d * m * m..(d + 1) * m * m],
            &p.q_sqrt_log_diag[d * m..(d + 1) * m],
            m,
        );
        let s = &l_d * l_d.transpose();
        kl_u += 0.5 * (s.trace() + m_d.norm_squared() - m as f64 - s.determinant().ln());
    }
    if config.lengthscale_per_pdp && config.lengthscale_spread > 0.0 {
        let mean = p.log_lengthscales.iter().sum::<f64>() / dims as f64;
        kl_u += p
            .log_lengthscales
            .iter()
            .map(|v| (v - mean).powi(2) / (2.0 * config.lengthscale_spread.powi(2)))
            .sum::<f64>();
    }
    let kt = DMatrix::from_fn(n, n, |r, c| {
        se(
            &data.times[r..=r],
            &data.times[c..=c],
            &[p.log_time_lengthscale],
            0.0,
        ) + if r == c {
            config.latent_white_noise + config.jitter
        } else {
            0.0
        }
    });
    let kt_inv = kt.clone().try_inverse().unwrap();
    let mu = DVector::from_column_slice(&p.mu);
    let s = DMatrix::from_diagonal(&DVector::from_iterator(n, p.log_s.iter().map(|v| v.exp())));
    let kl_x = 0.5
        * ((&kt_inv * s).trace() + (mu.transpose() * &kt_inv * &mu)[0] - (n * q) as f64
            + kt.determinant().ln()
            - p.log_s.iter().sum::<f64>());

    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() < 1e-10 * (1.0 + b.abs()),
            "{what}: {a} vs dense {b}"
        )
    };
    close(
        got.expected_log_likelihood,
        expected_ll,
        "expected log-likelihood",
    );
    close(got.kl_inducing, kl_u, "KL(q(U) || p(U))");
    close(got.kl_latent, kl_x, "KL(q(X) || p(X))");
    close(got.elbo, expected_ll - kl_u - kl_x, "ELBO");
    assert_eq!(got.safety, 0.0);
}

/// With every PDP observed at known inputs (latent variances ~0) and the optimal `q(U)`, the
/// data part of the ELBO is Titsias's collapsed bound of sparse GP regression.
#[test]
fn with_every_pdp_observed_at_known_inputs_the_elbo_is_sparse_gp_regression() {
    let (n, dims, m) = (15, 2, 5);
    let inputs: Vec<f64> = (0..n)
        .map(|i| -2.0 + 4.0 * i as f64 / (n - 1) as f64)
        .collect();
    let outputs = |x: f64| [x.sin(), (0.5 * x).cos() - 0.3 * x];
    let samples: Vec<Sample> = inputs
        .iter()
        .enumerate()
        .map(|(i, &x)| Sample::new(i as f64, outputs(x).iter().copied().enumerate().collect()))
        .collect();
    let space = PdpSpace::unbounded(dims, n as f64);
    // Titsias's bound is for one kernel shared by the outputs.
    let config = GplvmConfig {
        latent_dims: 1,
        inducing: m,
        lengthscale_per_pdp: false,
        lengthscale_spread: 0.0,
        signal_per_pdp: false,
        ..GplvmConfig::default()
    };
    let mut sut = Gplvm::new(&space, &samples, config.clone()).unwrap();
    let data = sut.data().clone();

    let mut p = sut.params().unwrap();
    p.mu = inputs.clone();
    p.log_s = vec![-60.0; n];
    p.z = vec![-1.8, -0.9, 0.1, 1.0, 1.9];
    p.log_lengthscales = vec![(0.8f64).ln()];
    p.log_variance = (1.5f64).ln();
    let sigma2: f64 = 0.04;
    p.log_noise = vec![sigma2.ln(); dims];

    // Titsias's optimal whitened q(u): S = (I + A Aᵀ/σ²)⁻¹, m = S A y / σ², A = Lz⁻¹ Kzx.
    let kzz = DMatrix::from_fn(m, m, |r, c| {
        se(
            &p.z[r..=r],
            &p.z[c..=c],
            &p.log_lengthscales,
            p.log_variance,
        ) + if r == c { config.jitter } else { 0.0 }
    });
    let kzx = DMatrix::from_fn(m, n, |r, c| {
        se(
            &p.z[r..=r],
            &inputs[c..=c],
            &p.log_lengthscales,
            p.log_variance,
        )
    });
    let lz = kzz.cholesky().unwrap().l();
    let a = lz.solve_lower_triangular(&kzx).unwrap();
    let s_opt = (DMatrix::identity(m, m) + &a * a.transpose() / sigma2)
        .try_inverse()
        .unwrap();
    let l_opt = s_opt.clone().cholesky().unwrap().l();
    let mut bound = 0.0;
    p.q_mu.clear();
    p.q_sqrt_raw.clear();
    p.q_sqrt_log_diag.clear();
    for d in 0..dims {
        let y = DVector::from_iterator(n, (0..n).map(|i| data.y[i * dims + d]));
        let m_opt = &s_opt * &a * &y / sigma2;
        p.q_mu.extend(m_opt.iter());
        for r in 0..m {
            for c in 0..m {
                p.q_sqrt_raw.push(if r > c { l_opt[(r, c)] } else { 0.0 });
            }
            p.q_sqrt_log_diag.push(l_opt[(r, r)].ln());
        }
        // log N(y | 0, Qnn + σ² I) − tr(Knn − Qnn) / (2σ²).
        let qnn = a.transpose() * &a;
        let cov = &qnn + DMatrix::identity(n, n) * sigma2;
        let chol = cov.clone().cholesky().unwrap();
        let log_det = 2.0 * chol.l().diagonal().iter().map(|v| v.ln()).sum::<f64>();
        let quad = (y.transpose() * chol.solve(&y))[0];
        let trace = (0..n)
            .map(|i| p.log_variance.exp() - qnn[(i, i)])
            .sum::<f64>();
        bound += -0.5 * (n as f64 * (2.0 * PI).ln() + log_det + quad) - trace / (2.0 * sigma2);
    }
    sut.set_params(&p).unwrap();
    let batch: Vec<usize> = (0..n).collect();
    let terms = sut.elbo_terms(&batch, &vec![0.0; n]).unwrap();
    let data_part = terms.expected_log_likelihood - terms.kl_inducing;
    assert!(
        (data_part - bound).abs() < 1e-6 * bound.abs(),
        "ELBO data part {data_part} vs collapsed bound {bound}"
    );

    // And the optimum is an optimum: moving q(u) lowers it.
    let mut moved = p.clone();
    moved.q_mu[0] += 0.05;
    sut.set_params(&moved).unwrap();
    let worse = sut.elbo_terms(&batch, &vec![0.0; n]).unwrap();
    assert!(worse.expected_log_likelihood - worse.kl_inducing < data_part);
}
