use super::*;
use std::collections::BTreeMap;

fn samples() -> Vec<Sample> {
    (0..6)
        .map(|i| {
            let t = i as f64;
            let mut targets = BTreeMap::new();
            targets.insert(0, (t * 0.7).sin());
            if i % 2 == 0 {
                targets.insert(1, (t * 0.7).cos());
            }
            if i % 3 == 0 {
                targets.insert(2, t * 0.1);
            }
            Sample::new(t, targets)
        })
        .collect()
}

#[test]
fn the_closed_form_time_lengthscale_gradient_matches_finite_differences() {
    let space = PdpSpace::unbounded(3, 10.0);
    let mut sut = Gplvm::new(&space, &samples(), GplvmConfig::default()).unwrap();
    sut.fit(30).unwrap();
    let batch: Vec<usize> = (0..sut.len()).collect();
    let eps = vec![0.0; batch.len() * 2];
    let kl_at = |sut: &mut Gplvm, log_ls: f64| {
        let mut p = sut.params().unwrap();
        p.log_time_lengthscale = log_ls;
        sut.set_params(&p).unwrap();
        sut.elbo_terms(&batch, &eps).unwrap().kl_latent
    };
    let at = sut.params().unwrap().log_time_lengthscale;
    let h = 1e-5;
    let numeric = (kl_at(&mut sut, at + h) - kl_at(&mut sut, at - h)) / (2.0 * h);
    kl_at(&mut sut, at);
    sut.refresh_prior().unwrap();
    let analytic = sut.time_lengthscale_gradient().unwrap();
    assert!(
        (numeric - analytic).abs() < 1e-5 * (1.0 + numeric.abs()),
        "{numeric} vs {analytic}"
    );
}

#[test]
fn values_in_unobserved_slots_change_nothing_not_even_nan() {
    let space = PdpSpace::unbounded(3, 10.0);
    let mut sut = Gplvm::new(&space, &samples(), GplvmConfig::default()).unwrap();
    let batch: Vec<usize> = (0..sut.len()).collect();
    let eps: Vec<f64> = (0..batch.len() * 2)
        .map(|i| (i as f64 * 0.9).sin())
        .collect();
    let clean = sut.elbo_terms(&batch, &eps).unwrap();
    for poison in [f64::NAN, 1e300, -7.0] {
        let y: Vec<f64> = sut
            .data
            .y
            .iter()
            .zip(&sut.data.mask)
            .map(|(&y, &m)| if m > 0.0 { y } else { poison })
            .collect();
        sut.data.y = y;
        let poisoned = sut.elbo_terms(&batch, &eps).unwrap();
        assert_eq!(
            poisoned.elbo.to_bits(),
            clean.elbo.to_bits(),
            "poison {poison}"
        );
        let batch_elbo = sut.elbo_graph(&batch, &eps, true).unwrap().0;
        let grads = batch_elbo.backward().unwrap();
        let g = grads
            .get(sut.v.as_tensor())
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f64>()
            .unwrap();
        assert!(
            g.iter().all(|v| v.is_finite()),
            "poison {poison} reached the gradient"
        );
    }
}
