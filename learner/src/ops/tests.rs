use super::*;
use candle_core::{DType, Device, Var};

fn tensor(rows: usize, cols: usize, data: &[f64]) -> Tensor {
    Tensor::from_slice(data, (rows, cols), &Device::Cpu).unwrap()
}

fn spd(n: usize, seed: f64) -> Vec<f64> {
    // B Bᵀ + n I for a fixed pseudo-random B.
    let b: Vec<f64> = (0..n * n)
        .map(|i| ((i as f64 + seed) * 0.7).sin())
        .collect();
    let mut a = vec![0.0; n * n];
    for r in 0..n {
        for c in 0..n {
            a[r * n + c] = (0..n).map(|k| b[r * n + k] * b[c * n + k]).sum::<f64>()
                + if r == c { n as f64 } else { 0.0 };
        }
    }
    a
}

fn to_vec(t: &Tensor) -> Vec<f64> {
    t.flatten_all().unwrap().to_vec1::<f64>().unwrap()
}

/// A scalar function of the op's output with a non-trivial gradient.
fn weights(len: usize) -> Vec<f64> {
    (0..len)
        .map(|i| (i as f64 * 1.3).cos() + 0.1 * i as f64)
        .collect()
}

fn loss(y: &Tensor) -> Tensor {
    let w = Tensor::from_vec(weights(y.elem_count()), y.shape(), y.device()).unwrap();
    (y * w).unwrap().sum_all().unwrap()
}

/// Central finite differences of `f` at `x`, perturbing entry `i` and, if `symmetric`, its
/// mirror image too (for functions of a symmetric matrix).
fn finite_difference(f: &dyn Fn(&[f64]) -> f64, x: &[f64], i: usize, mirror: Option<usize>) -> f64 {
    let h = 1e-6;
    let mut up = x.to_vec();
    let mut down = x.to_vec();
    up[i] += h;
    down[i] -= h;
    if let Some(j) = mirror.filter(|&j| j != i) {
        up[j] += h;
        down[j] -= h;
    }
    (f(&up) - f(&down)) / (2.0 * h)
}

#[test]
fn cholesky_reproduces_the_matrix() {
    let n = 5;
    let a = spd(n, 0.0);
    let l = cholesky(&tensor(n, n, &a)).unwrap();
    let back = l.matmul(&l.t().unwrap()).unwrap();
    for (x, y) in to_vec(&back).iter().zip(&a) {
        assert!((x - y).abs() < 1e-10);
    }
    let upper = to_vec(&l);
    for r in 0..n {
        for c in r + 1..n {
            assert_eq!(upper[r * n + c], 0.0);
        }
    }
}

#[test]
fn cholesky_gradient_matches_finite_differences() {
    let n = 4;
    let a = spd(n, 1.0);
    let var = Var::from_tensor(&tensor(n, n, &a)).unwrap();
    let grads = loss(&cholesky(var.as_tensor()).unwrap())
        .backward()
        .unwrap();
    let analytic = to_vec(grads.get(var.as_tensor()).unwrap());
    let f = |x: &[f64]| to_vec(&loss(&cholesky(&tensor(n, n, x)).unwrap()))[0];
    for r in 0..n {
        for c in 0..=r {
            // Perturbing a symmetric matrix symmetrically moves both entries.
            let numeric = finite_difference(&f, &a, r * n + c, Some(c * n + r));
            let analytic = if r == c {
                analytic[r * n + c]
            } else {
                analytic[r * n + c] + analytic[c * n + r]
            };
            assert!(
                (numeric - analytic).abs() < 1e-6,
                "({r},{c}): {numeric} vs {analytic}"
            );
        }
    }
}

#[test]
fn a_matrix_that_is_not_positive_definite_is_refused() {
    let a = tensor(2, 2, &[1.0, 2.0, 2.0, 1.0]);
    let message = cholesky(&a).unwrap_err().to_string();
    assert!(message.contains("not positive definite"), "{message}");
}

fn lower_factor(n: usize) -> Vec<f64> {
    let a = spd(n, 2.0);
    to_vec(&cholesky(&tensor(n, n, &a)).unwrap())
}

fn check_solve_gradients(transposed: bool) {
    let (n, k) = (4, 3);
    let l = lower_factor(n);
    let b: Vec<f64> = (0..n * k).map(|i| (i as f64 * 0.37).sin()).collect();
    let solve = |l: &Tensor, b: &Tensor| {
        if transposed {
            solve_lower_transposed(l, b)
        } else {
            solve_lower(l, b)
        }
        .unwrap()
    };
    let lv = Var::from_tensor(&tensor(n, n, &l)).unwrap();
    let bv = Var::from_tensor(&tensor(n, k, &b)).unwrap();
    let grads = loss(&solve(lv.as_tensor(), bv.as_tensor()))
        .backward()
        .unwrap();
    let grad_l = to_vec(grads.get(lv.as_tensor()).unwrap());
    let grad_b = to_vec(grads.get(bv.as_tensor()).unwrap());
    let f_l = |x: &[f64]| to_vec(&loss(&solve(&tensor(n, n, x), &tensor(n, k, &b))))[0];
    let f_b = |x: &[f64]| to_vec(&loss(&solve(&tensor(n, n, &l), &tensor(n, k, x))))[0];
    for r in 0..n {
        for c in 0..=r {
            let numeric = finite_difference(&f_l, &l, r * n + c, None);
            assert!((numeric - grad_l[r * n + c]).abs() < 1e-6, "L({r},{c})");
        }
    }
    for (i, analytic) in grad_b.iter().enumerate() {
        let numeric = finite_difference(&f_b, &b, i, None);
        assert!((numeric - analytic).abs() < 1e-6, "B[{i}]");
    }
}

#[test]
fn solve_lower_gradients_match_finite_differences() {
    check_solve_gradients(false);
}

#[test]
fn solve_lower_transposed_gradients_match_finite_differences() {
    check_solve_gradients(true);
}

#[test]
fn solves_are_inverses_of_multiplication() {
    let n = 5;
    let l = tensor(n, n, &lower_factor(n));
    let b = tensor(
        n,
        2,
        &(0..2 * n).map(|i| i as f64 - 3.0).collect::<Vec<_>>(),
    );
    let x = solve_lower(&l, &b).unwrap();
    let back = l.matmul(&x).unwrap();
    for (p, q) in to_vec(&back).iter().zip(to_vec(&b)) {
        assert!((p - q).abs() < 1e-10);
    }
    let y = solve_lower_transposed(&l, &b).unwrap();
    let back = l.t().unwrap().matmul(&y).unwrap();
    for (p, q) in to_vec(&back).iter().zip(to_vec(&b)) {
        assert!((p - q).abs() < 1e-10);
    }
}

#[test]
fn squared_distances_and_their_gradients_match_the_broadcast_form() {
    let (batch, m, n, q) = (2, 3, 4, 2);
    let a: Vec<f64> = (0..batch * m * q)
        .map(|i| (i as f64 * 0.91).sin())
        .collect();
    let b: Vec<f64> = (0..batch * n * q)
        .map(|i| (i as f64 * 0.53).cos())
        .collect();
    let at = Tensor::from_vec(a.clone(), (batch, m, q), &Device::Cpu).unwrap();
    let bt = Tensor::from_vec(b.clone(), (batch, n, q), &Device::Cpu).unwrap();
    let broadcast = |a: &Tensor, b: &Tensor| {
        let diff = a
            .unsqueeze(2)
            .unwrap()
            .broadcast_sub(&b.unsqueeze(1).unwrap())
            .unwrap();
        diff.sqr().unwrap().sum(3).unwrap()
    };
    assert_eq!(
        to_vec(&squared_distances(&at, &bt).unwrap()),
        to_vec(&broadcast(&at, &bt))
    );
    let av = Var::from_tensor(&at).unwrap();
    let bv = Var::from_tensor(&bt).unwrap();
    let grads = loss(&squared_distances(av.as_tensor(), bv.as_tensor()).unwrap())
        .backward()
        .unwrap();
    let reference = loss(&broadcast(av.as_tensor(), bv.as_tensor()))
        .backward()
        .unwrap();
    for var in [&av, &bv] {
        let ours = to_vec(grads.get(var.as_tensor()).unwrap());
        let theirs = to_vec(reference.get(var.as_tensor()).unwrap());
        for (x, y) in ours.iter().zip(&theirs) {
            assert!((x - y).abs() < 1e-12, "{x} vs {y}");
        }
    }
    // One operand twice (a kernel's Kzz): both gradients land on it.
    let grads = loss(&squared_distances(av.as_tensor(), av.as_tensor()).unwrap())
        .backward()
        .unwrap();
    let reference = loss(&broadcast(av.as_tensor(), av.as_tensor()))
        .backward()
        .unwrap();
    let ours = to_vec(grads.get(av.as_tensor()).unwrap());
    let theirs = to_vec(reference.get(av.as_tensor()).unwrap());
    for (x, y) in ours.iter().zip(&theirs) {
        assert!((x - y).abs() < 1e-12, "{x} vs {y}");
    }
    let mismatched = Tensor::zeros((batch, n, q + 1), DType::F64, &Device::Cpu).unwrap();
    let message = squared_distances(&at, &mismatched).unwrap_err().to_string();
    assert!(message.contains("do not match"), "{message}");
}

#[test]
fn batched_solves_and_their_gradients_match_one_at_a_time() {
    // A batch runs row-major substitutions, one system nalgebra's solves.
    let (n, k) = (5, 7);
    let factors = [
        lower_factor(n),
        to_vec(&cholesky(&tensor(n, n, &spd(n, 5.0))).unwrap()),
    ];
    let rhs: Vec<Vec<f64>> = (0..2)
        .map(|b| {
            (0..n * k)
                .map(|i| ((i + 31 * b) as f64 * 0.29).sin())
                .collect()
        })
        .collect();
    for transposed in [false, true] {
        let solve = |l: &Tensor, b: &Tensor| {
            if transposed {
                solve_lower_transposed(l, b)
            } else {
                solve_lower(l, b)
            }
            .unwrap()
        };
        let lv =
            Var::from_tensor(&Tensor::from_vec(factors.concat(), (2, n, n), &Device::Cpu).unwrap())
                .unwrap();
        let bv =
            Var::from_tensor(&Tensor::from_vec(rhs.concat(), (2, n, k), &Device::Cpu).unwrap())
                .unwrap();
        let x = solve(lv.as_tensor(), bv.as_tensor());
        let w = Tensor::from_vec(weights(2 * n * k), (2, n, k), &Device::Cpu).unwrap();
        let grads = (&x * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let (x, grad_l, grad_b) = (
            to_vec(&x),
            to_vec(grads.get(lv.as_tensor()).unwrap()),
            to_vec(grads.get(bv.as_tensor()).unwrap()),
        );
        for b in 0..2 {
            let l1 = Var::from_tensor(&tensor(n, n, &factors[b])).unwrap();
            let b1 = Var::from_tensor(&tensor(n, k, &rhs[b])).unwrap();
            let x1 = solve(l1.as_tensor(), b1.as_tensor());
            let w1 = w.get(b).unwrap();
            let g1 = (&x1 * &w1).unwrap().sum_all().unwrap().backward().unwrap();
            let pairs = [
                (&x[b * n * k..(b + 1) * n * k], to_vec(&x1)),
                (
                    &grad_l[b * n * n..(b + 1) * n * n],
                    to_vec(g1.get(l1.as_tensor()).unwrap()),
                ),
                (
                    &grad_b[b * n * k..(b + 1) * n * k],
                    to_vec(g1.get(b1.as_tensor()).unwrap()),
                ),
            ];
            for (batched, single) in pairs {
                for (p, q) in batched.iter().zip(&single) {
                    assert!((p - q).abs() < 1e-12, "transposed {transposed}: {p} vs {q}");
                }
            }
        }
    }
    let singular = Tensor::zeros((2, n, n), DType::F64, &Device::Cpu).unwrap();
    let b = Tensor::ones((2, n, k), DType::F64, &Device::Cpu).unwrap();
    assert!(
        solve_lower(&singular, &b)
            .unwrap_err()
            .to_string()
            .contains("singular")
    );
}

#[test]
fn batched_factorisations_match_one_at_a_time() {
    let n = 3;
    let a0 = spd(n, 3.0);
    let a1 = spd(n, 4.0);
    let batch =
        Tensor::from_vec([a0.clone(), a1.clone()].concat(), (2, n, n), &Device::Cpu).unwrap();
    let l = to_vec(&cholesky(&batch).unwrap());
    assert_eq!(
        &l[..n * n],
        &to_vec(&cholesky(&tensor(n, n, &a0)).unwrap())[..]
    );
    assert_eq!(
        &l[n * n..],
        &to_vec(&cholesky(&tensor(n, n, &a1)).unwrap())[..]
    );
    // The batched backward pass (row-major) agrees with one matrix's (nalgebra's).
    let n = 6;
    let (a0, a1) = (spd(n, 6.0), spd(n, 7.0));
    let var = Var::from_tensor(
        &Tensor::from_vec([a0.clone(), a1.clone()].concat(), (2, n, n), &Device::Cpu).unwrap(),
    )
    .unwrap();
    let grads = loss(&cholesky(var.as_tensor()).unwrap())
        .backward()
        .unwrap();
    let batched = to_vec(grads.get(var.as_tensor()).unwrap());
    let w = weights(2 * n * n);
    for (b, a) in [a0, a1].iter().enumerate() {
        let single = Var::from_tensor(&tensor(n, n, a)).unwrap();
        let wb = tensor(n, n, &w[b * n * n..(b + 1) * n * n]);
        let g = (cholesky(single.as_tensor()).unwrap() * wb)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let single = to_vec(g.get(single.as_tensor()).unwrap());
        for (p, q) in batched[b * n * n..(b + 1) * n * n].iter().zip(&single) {
            assert!((p - q).abs() < 1e-12, "{p} vs {q}");
        }
    }
}
