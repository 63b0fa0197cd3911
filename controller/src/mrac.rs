//! Model reference adaptive control (thesis §3.1) with a Lyapunov adaptation law.
//!
//! * Plant (eq. 3.5): `Ṡ = −A S + B u`, `S ∈ Rⁿ`, `u ∈ Rᵐ`.
//! * Control law (eq. 3.6): `u = Φ1 r − Φ2 S`.
//! * Reference model (eq. 3.9): `Ṡm = −Am Sm + Bm r`; tracking error `e = S − Sm` (eq. 3.8).
//! * Adaptation law, re-derived: if `B = B̂ Λ` with `B̂` known and `Λ` diagonal positive (for a
//!   scalar plant `B̂ = sgn(B)`, `Λ = |B|`), and `P > 0` solves `FᵀP + PF = −Q` for the model's
//!   `F = −Am`, then with `Φ̃ = Φ − Φ*` (`Φ*` the matching gains, `−A − BΦ2* = −Am`,
//!   `BΦ1* = Bm`)
//!   `V = eᵀPe + (1/γ)[tr(Φ̃2ᵀ Λ Φ̃2) + tr(Φ̃1ᵀ Λ Φ̃1)]`
//!   has `V̇ = −eᵀQe + 2eᵀPB(Φ̃1 r − Φ̃2 S) + (2/γ)[tr(Φ̃2ᵀ Λ Φ̇2) + tr(Φ̃1ᵀ Λ Φ̇1)]`, and the law
//!   `Φ̇2 = γ B̂ᵀ P e Sᵀ`, `Φ̇1 = −γ B̂ᵀ P e rᵀ`
//!   cancels the cross terms, leaving `V̇ = −eᵀQe ≤ 0`. For a scalar plant with `P = 1` this is
//!   the thesis's eq. 3.15 with the `γ` and `sgn(B)` it drops in places restored:
//!   `φ̇1 = −γ e r sgn(B)`, `φ̇2 = γ e S sgn(B)`.
//!
//! Integration is fixed-step RK4 over the joint state `(S, Sm, Φ1, Φ2)`, the reference held
//! over each step.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use crate::ControllerError;

/// `Ṡ = −A S + B u`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearPlant {
    /// `A`, `n × n`.
    pub a: DMatrix<f64>,
    /// `B`, `n × m`.
    pub b: DMatrix<f64>,
}

/// `Ṡm = −Am Sm + Bm r`.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceModel {
    /// `Am`, `n × n`, with every eigenvalue of positive real part (so `−Am` is Hurwitz).
    pub a: DMatrix<f64>,
    /// `Bm`, `n × p`.
    pub b: DMatrix<f64>,
}

impl LinearPlant {
    /// A scalar plant `ẏ = −a y + b u`.
    pub fn scalar(a: f64, b: f64) -> Self {
        Self {
            a: DMatrix::from_element(1, 1, a),
            b: DMatrix::from_element(1, 1, b),
        }
    }
}

impl ReferenceModel {
    /// A scalar model `ẏm = −am ym + bm r`.
    pub fn scalar(a: f64, b: f64) -> Self {
        Self {
            a: DMatrix::from_element(1, 1, a),
            b: DMatrix::from_element(1, 1, b),
        }
    }

    /// The 2 % settling time of the model, `4 / min Re λ(Am)`.
    ///
    /// # Errors
    /// [`ControllerError::Unstable`] when `−Am` is not Hurwitz.
    pub fn settling_time(&self) -> Result<f64, ControllerError> {
        let slowest = self
            .a
            .complex_eigenvalues()
            .iter()
            .map(|l| l.re)
            .fold(f64::INFINITY, f64::min);
        if slowest > 0.0 {
            Ok(4.0 / slowest)
        } else {
            Err(ControllerError::Unstable(slowest))
        }
    }
}

/// `Φ̇2 = γ B̂ᵀ P e Sᵀ`, `Φ̇1 = −γ B̂ᵀ P e rᵀ`.
#[derive(Debug, Clone, PartialEq)]
pub struct AdaptationLaw {
    /// Adaptation gain `γ > 0`.
    pub gamma: f64,
    /// `P > 0`, `n × n`.
    pub p: DMatrix<f64>,
    /// The known part `B̂` of `B = B̂ Λ`, `n × m`.
    pub b_hat: DMatrix<f64>,
}

impl AdaptationLaw {
    /// The scalar law of the thesis: `P = 1`, `B̂ = sgn(B)`.
    pub fn scalar(gamma: f64, b: f64) -> Self {
        Self {
            gamma,
            p: DMatrix::from_element(1, 1, 1.0),
            b_hat: DMatrix::from_element(1, 1, b.signum()),
        }
    }

    /// The law with `P` solving `FᵀP + PF = −I` for `F = −Am`, and `B̂` given.
    ///
    /// # Errors
    /// [`ControllerError::Unstable`] when `−Am` is not Hurwitz; [`ControllerError::Shape`] for
    /// mismatched sizes.
    pub fn lyapunov(
        model: &ReferenceModel,
        b_hat: DMatrix<f64>,
        gamma: f64,
    ) -> Result<Self, ControllerError> {
        model.settling_time()?;
        let n = model.a.nrows();
        if b_hat.nrows() != n {
            return Err(ControllerError::Shape(format!(
                "B̂ has {} rows, the model {n}",
                b_hat.nrows()
            )));
        }
        let p = solve_lyapunov(&(-&model.a), &DMatrix::identity(n, n))?;
        Ok(Self { gamma, p, b_hat })
    }
}

/// Solves `FᵀP + PF = −Q` by vectorisation (`n` is small).
///
/// # Errors
/// [`ControllerError::Unstable`] when the system is singular.
pub fn solve_lyapunov(f: &DMatrix<f64>, q: &DMatrix<f64>) -> Result<DMatrix<f64>, ControllerError> {
    let n = f.nrows();
    let eye = DMatrix::<f64>::identity(n, n);
    let ft = f.transpose();
    let system = eye.kronecker(&ft) + ft.kronecker(&eye);
    let rhs = DVector::from_iterator(n * n, q.iter().map(|v| -v));
    let vec_p = system
        .lu()
        .solve(&rhs)
        .ok_or(ControllerError::Unstable(0.0))?;
    let p = DMatrix::from_column_slice(n, n, vec_p.as_slice());
    Ok((&p + p.transpose()) * 0.5)
}

/// The state of the adaptive loop.
#[derive(Debug, Clone, PartialEq)]
pub struct MracState {
    /// Time (s).
    pub t: f64,
    /// Plant state `S`.
    pub s: DVector<f64>,
    /// Reference-model state `Sm`.
    pub sm: DVector<f64>,
    /// Feedforward gain `Φ1`, `m × p`.
    pub phi1: DMatrix<f64>,
    /// Feedback gain `Φ2`, `m × n`.
    pub phi2: DMatrix<f64>,
}

/// Plant, reference model, law and state together.
#[derive(Debug, Clone)]
pub struct Mrac {
    /// The plant.
    pub plant: LinearPlant,
    /// The reference model.
    pub model: ReferenceModel,
    /// The adaptation law.
    pub law: AdaptationLaw,
    /// The state.
    pub state: MracState,
}

struct Derivative {
    s: DVector<f64>,
    sm: DVector<f64>,
    phi1: DMatrix<f64>,
    phi2: DMatrix<f64>,
}

impl Mrac {
    /// A loop at rest: zero states and gains.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for matrices that do not fit together.
    pub fn new(
        plant: LinearPlant,
        model: ReferenceModel,
        law: AdaptationLaw,
    ) -> Result<Self, ControllerError> {
        let n = plant.a.nrows();
        let m = plant.b.ncols();
        let p = model.b.ncols();
        let square = |x: &DMatrix<f64>| x.nrows() == x.ncols();
        if !square(&plant.a)
            || plant.b.nrows() != n
            || !square(&model.a)
            || model.a.nrows() != n
            || model.b.nrows() != n
        {
            return Err(ControllerError::Shape(
                "A, Am must be n×n and B, Bm n×m, n×p".into(),
            ));
        }
        if law.p.nrows() != n || law.b_hat.shape() != (n, m) {
            return Err(ControllerError::Shape("P must be n×n and B̂ n×m".into()));
        }
        let state = MracState {
            t: 0.0,
            s: DVector::zeros(n),
            sm: DVector::zeros(n),
            phi1: DMatrix::zeros(m, p),
            phi2: DMatrix::zeros(m, n),
        };
        Ok(Self {
            plant,
            model,
            law,
            state,
        })
    }

    /// The control `u = Φ1 r − Φ2 S`.
    pub fn control(&self, r: &DVector<f64>) -> DVector<f64> {
        &self.state.phi1 * r - &self.state.phi2 * &self.state.s
    }

    fn derivative(&self, x: &MracState, r: &DVector<f64>) -> Derivative {
        let u = &x.phi1 * r - &x.phi2 * &x.s;
        let e = &x.s - &x.sm;
        let pe = self.law.b_hat.transpose() * &self.law.p * &e * self.law.gamma;
        Derivative {
            s: -&self.plant.a * &x.s + &self.plant.b * u,
            sm: -&self.model.a * &x.sm + &self.model.b * r,
            phi1: -(&pe * r.transpose()),
            phi2: &pe * x.s.transpose(),
        }
    }

    fn shifted(x: &MracState, d: &Derivative, h: f64) -> MracState {
        MracState {
            t: x.t + h,
            s: &x.s + &d.s * h,
            sm: &x.sm + &d.sm * h,
            phi1: &x.phi1 + &d.phi1 * h,
            phi2: &x.phi2 + &d.phi2 * h,
        }
    }

    /// One RK4 step of length `dt` with the reference held at `r`.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for a reference of the wrong length,
    /// [`ControllerError::NotFinite`] for non-finite entries, [`ControllerError::Setting`] for a step that is not positive,
    /// [`ControllerError::Diverged`] when the state leaves the finite numbers (nothing is
    /// changed then).
    pub fn step(&mut self, r: &DVector<f64>, dt: f64) -> Result<(), ControllerError> {
        check_input("the reference r", r, self.model.b.ncols())?;
        check_interval(dt)?;
        let x = &self.state;
        let k1 = self.derivative(x, r);
        let k2 = self.derivative(&Self::shifted(x, &k1, dt / 2.0), r);
        let k3 = self.derivative(&Self::shifted(x, &k2, dt / 2.0), r);
        let k4 = self.derivative(&Self::shifted(x, &k3, dt), r);
        let w = dt / 6.0;
        let next = MracState {
            t: x.t + dt,
            s: &x.s + (&k1.s + &k2.s * 2.0 + &k3.s * 2.0 + &k4.s) * w,
            sm: &x.sm + (&k1.sm + &k2.sm * 2.0 + &k3.sm * 2.0 + &k4.sm) * w,
            phi1: &x.phi1 + (&k1.phi1 + &k2.phi1 * 2.0 + &k3.phi1 * 2.0 + &k4.phi1) * w,
            phi2: &x.phi2 + (&k1.phi2 + &k2.phi2 * 2.0 + &k3.phi2 * 2.0 + &k4.phi2) * w,
        };
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(next.s.as_slice())
            && finite(next.sm.as_slice())
            && finite(next.phi1.as_slice())
            && finite(next.phi2.as_slice()))
        {
            return Err(ControllerError::Diverged(format!("at t = {} s", x.t)));
        }
        self.state = next;
        Ok(())
    }

    /// The gains that make the closed loop the reference model (least squares where `B` is not
    /// square): `B Φ2* = Am − A`, `B Φ1* = Bm`.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] when `B` has no left inverse.
    pub fn matching_gains(&self) -> Result<(DMatrix<f64>, DMatrix<f64>), ControllerError> {
        let b = &self.plant.b;
        let pinv = b
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|e| ControllerError::Shape(format!("B has no pseudo-inverse: {e}")))?;
        Ok((
            &pinv * &self.model.b,
            &pinv * (&self.model.a - &self.plant.a),
        ))
    }

    /// The Lyapunov function `V` of the derivation, at the current state.
    ///
    /// # Errors
    /// As [`Self::matching_gains`]; [`ControllerError::Shape`] when `B` is not `B̂ Λ` with `Λ`
    /// diagonal.
    pub fn lyapunov_value(&self) -> Result<f64, ControllerError> {
        let (phi1_star, phi2_star) = self.matching_gains()?;
        let lambda = self
            .law
            .b_hat
            .clone()
            .pseudo_inverse(1e-12)
            .map_err(|e| ControllerError::Shape(format!("B̂ has no pseudo-inverse: {e}")))?
            * &self.plant.b;
        let e = &self.state.s - &self.state.sm;
        let d1 = &self.state.phi1 - phi1_star;
        let d2 = &self.state.phi2 - phi2_star;
        let weighted = |d: &DMatrix<f64>| (d.transpose() * &lambda * d).trace();
        Ok(
            (e.transpose() * &self.law.p * &e)[0]
                + (weighted(&d1) + weighted(&d2)) / self.law.gamma,
        )
    }
}

/// A reference signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Input {
    /// A square wave starting at `+amplitude` at `t = 0`.
    Square {
        /// Amplitude.
        amplitude: f64,
        /// Period (s).
        period: f64,
    },
    /// A constant.
    Constant(f64),
}

impl Input {
    /// The value at `t`.
    pub fn at(&self, t: f64) -> f64 {
        match *self {
            Self::Square { amplitude, period } => {
                if (t / period).rem_euclid(1.0) < 0.5 {
                    amplitude
                } else {
                    -amplitude
                }
            }
            Self::Constant(v) => v,
        }
    }
}

/// A simulated scalar trajectory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalarTrace {
    /// Times (s).
    pub t: Vec<f64>,
    /// Plant output.
    pub y: Vec<f64>,
    /// Reference-model output.
    pub ym: Vec<f64>,
    /// Feedforward gain.
    pub phi1: Vec<f64>,
    /// Feedback gain.
    pub phi2: Vec<f64>,
}

/// Simulates a single-input single-output loop from rest until `t_end`, recording every step.
///
/// # Errors
/// [`ControllerError::Shape`] for a loop that is not scalar; [`ControllerError::Setting`] for a
/// non-positive `dt` or `t_end`.
pub fn simulate_scalar(
    mrac: &mut Mrac,
    input: Input,
    dt: f64,
    t_end: f64,
) -> Result<ScalarTrace, ControllerError> {
    if mrac.plant.a.nrows() != 1 || mrac.plant.b.ncols() != 1 || mrac.model.b.ncols() != 1 {
        return Err(ControllerError::Shape(
            "a scalar trace needs a scalar loop".into(),
        ));
    }
    auc_ipc::setting::positive("dt", dt)?;
    auc_ipc::setting::positive("t_end", t_end)?;
    let steps = (t_end / dt).round() as usize;
    let mut trace = ScalarTrace {
        t: Vec::new(),
        y: Vec::new(),
        ym: Vec::new(),
        phi1: Vec::new(),
        phi2: Vec::new(),
    };
    let record = |m: &Mrac, trace: &mut ScalarTrace| {
        trace.t.push(m.state.t);
        trace.y.push(m.state.s[0]);
        trace.ym.push(m.state.sm[0]);
        trace.phi1.push(m.state.phi1[(0, 0)]);
        trace.phi2.push(m.state.phi2[(0, 0)]);
    };
    record(mrac, &mut trace);
    for _ in 0..steps {
        let r = DVector::from_element(1, input.at(mrac.state.t));
        mrac.step(&r, dt)?;
        record(mrac, &mut trace);
    }
    Ok(trace)
}

/// MRAC against a measured plant: whatever produces `S` (a simulator, a robot) is the plant.
/// Each [`Self::update`] takes the measured state and the reference, integrates the reference
/// model and the adaptation law over the control interval with both held (RK4), and returns the
/// control for the next interval.
#[derive(Debug, Clone)]
pub struct AdaptiveController {
    /// The reference model (may be replaced between segments of a schedule).
    pub model: ReferenceModel,
    /// The adaptation law.
    pub law: AdaptationLaw,
    /// Reference-model state.
    pub sm: DVector<f64>,
    /// Feedforward gain.
    pub phi1: DMatrix<f64>,
    /// Feedback gain.
    pub phi2: DMatrix<f64>,
}

impl AdaptiveController {
    /// Starts with the reference model at the measured state `s0` and the gains `Φ1 = I`,
    /// `Φ2 = 0` (apply the reference as it is until adaptation says otherwise).
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for mismatched sizes; [`ControllerError::Unstable`] when the
    /// reference model is not stable.
    pub fn new(
        model: ReferenceModel,
        law: AdaptationLaw,
        s0: DVector<f64>,
    ) -> Result<Self, ControllerError> {
        model.settling_time()?;
        let n = model.a.nrows();
        let m = law.b_hat.ncols();
        if s0.len() != n || model.b.ncols() != m || law.b_hat.nrows() != n || law.p.nrows() != n {
            return Err(ControllerError::Shape(
                "model, law and state sizes differ".into(),
            ));
        }
        Ok(Self {
            model,
            law,
            sm: s0,
            phi1: DMatrix::identity(m, m),
            phi2: DMatrix::zeros(m, n),
        })
    }

    /// The control `u = Φ1 r − Φ2 S` for the next interval, after advancing the reference model
    /// and the gains by `dt` with the measured `s` and the reference `r` held.
    ///
    /// # Errors
    /// [`ControllerError::Shape`] for a measurement or reference of the wrong length,
    /// [`ControllerError::NotFinite`] for non-finite entries, [`ControllerError::Setting`] for an interval that is not positive,
    /// [`ControllerError::Diverged`] when the gains leave the finite numbers (nothing is changed
    /// then).
    pub fn update(
        &mut self,
        s: &DVector<f64>,
        r: &DVector<f64>,
        dt: f64,
    ) -> Result<DVector<f64>, ControllerError> {
        check_input("the measured state s", s, self.sm.len())?;
        check_input("the reference r", r, self.model.b.ncols())?;
        check_interval(dt)?;
        // With `s` and `r` held, the gains' rates depend on the interval's state only through
        // the reference model's `sm`: RK4 on `sm`, the gains integrated with the same weights.
        let derivative = |sm: &DVector<f64>| {
            let pe = self.law.b_hat.transpose() * &self.law.p * (s - sm) * self.law.gamma;
            (
                -&self.model.a * sm + &self.model.b * r,
                -(&pe * r.transpose()),
                &pe * s.transpose(),
            )
        };
        let sm = self.sm.clone();
        let k1 = derivative(&sm);
        let k2 = derivative(&(&sm + &k1.0 * (dt / 2.0)));
        let k3 = derivative(&(&sm + &k2.0 * (dt / 2.0)));
        let k4 = derivative(&(&sm + &k3.0 * dt));
        let w = dt / 6.0;
        let next_sm = &sm + (&k1.0 + &k2.0 * 2.0 + &k3.0 * 2.0 + &k4.0) * w;
        let next_phi1 = &self.phi1 + (&k1.1 + &k2.1 * 2.0 + &k3.1 * 2.0 + &k4.1) * w;
        let next_phi2 = &self.phi2 + (&k1.2 + &k2.2 * 2.0 + &k3.2 * 2.0 + &k4.2) * w;
        let u = &next_phi1 * r - &next_phi2 * s;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(next_sm.as_slice()) && finite(u.as_slice())) {
            return Err(ControllerError::Diverged("in a control interval".into()));
        }
        self.sm = next_sm;
        self.phi1 = next_phi1;
        self.phi2 = next_phi2;
        Ok(u)
    }
}

/// `v` has `len` entries, all finite.
fn check_input(what: &'static str, v: &DVector<f64>, len: usize) -> Result<(), ControllerError> {
    if v.len() != len {
        return Err(ControllerError::Shape(format!(
            "{what} has {} entries, expected {len}",
            v.len()
        )));
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(ControllerError::NotFinite {
            what,
            index: i,
            value: v[i],
        });
    }
    Ok(())
}

/// A time step that is positive and finite.
fn check_interval(dt: f64) -> Result<(), ControllerError> {
    Ok(auc_ipc::setting::positive("dt", dt)?)
}
