//! `auc mrac`: the scalar adaptive loop, simulated.

use anyhow::{Context as _, bail};
use auc_controller::mrac::{
    AdaptationLaw, Input, LinearPlant, Mrac, ReferenceModel, simulate_scalar,
};

use crate::cli::MracArgs;

/// Parses `X,Y` into two finite numbers, naming the option in errors.
fn pair(option: &str, text: &str) -> anyhow::Result<(f64, f64)> {
    let parts: Vec<&str> = text.split(',').collect();
    let [x, y] = parts.as_slice() else {
        bail!("--{option} takes two numbers separated by a comma, got '{text}'");
    };
    let parse = |s: &str| -> anyhow::Result<f64> {
        let v: f64 = s
            .trim()
            .parse()
            .with_context(|| format!("--{option}: '{s}' is not a number"))?;
        anyhow::ensure!(v.is_finite(), "--{option}: '{s}' is not finite");
        Ok(v)
    };
    Ok((parse(x)?, parse(y)?))
}

/// Parses `square:AMPLITUDE:PERIOD` or `constant:VALUE`.
fn input(text: &str) -> anyhow::Result<Input> {
    let parts: Vec<&str> = text.split(':').collect();
    let number = |s: &str| -> anyhow::Result<f64> {
        let v: f64 = s
            .parse()
            .with_context(|| format!("--input: '{s}' is not a number"))?;
        anyhow::ensure!(v.is_finite(), "--input: '{s}' is not finite");
        Ok(v)
    };
    match parts.as_slice() {
        ["square", amplitude, period] => {
            let period = number(period)?;
            anyhow::ensure!(period > 0.0, "--input: the period must be positive");
            Ok(Input::Square {
                amplitude: number(amplitude)?,
                period,
            })
        }
        ["constant", value] => Ok(Input::Constant(number(value)?)),
        _ => bail!("--input takes square:AMPLITUDE:PERIOD or constant:VALUE, got '{text}'"),
    }
}

/// The most integration steps one `auc mrac` records (each a line's worth of numbers in memory
/// and in the output).
pub const MAX_STEPS: f64 = 1_000_000.0;

/// Runs `auc mrac`.
///
/// # Errors
/// Malformed options, a plant with B = 0, an unstable reference model, or bad step sizes.
pub fn run(args: &MracArgs, out: &mut dyn std::io::Write) -> anyhow::Result<()> {
    let (a, b) = pair("plant", &args.plant)?;
    let (am, bm) = pair("reference-model", &args.reference_model)?;
    anyhow::ensure!(b != 0.0, "--plant: B = 0 leaves the plant uncontrollable");
    anyhow::ensure!(
        am > 0.0,
        "--reference-model: AM must be positive for ẏm = −AM ym + BM r to be stable"
    );
    anyhow::ensure!(
        args.gamma > 0.0 && args.gamma.is_finite(),
        "--gamma must be positive"
    );
    anyhow::ensure!(
        args.dt > 0.0 && args.dt.is_finite() && args.t_end > 0.0 && args.t_end.is_finite(),
        "--dt {} and --t-end {} must be positive finite numbers",
        args.dt,
        args.t_end
    );
    let steps = (args.t_end / args.dt).round();
    anyhow::ensure!(
        steps <= MAX_STEPS,
        "--t-end {} / --dt {} is {steps:e} steps; auc mrac records at most {MAX_STEPS:e} \
         (raise --dt or lower --t-end)",
        args.t_end,
        args.dt
    );
    let input = input(&args.input)?;
    let mut mrac = Mrac::new(
        LinearPlant::scalar(a, b),
        ReferenceModel::scalar(am, bm),
        AdaptationLaw::scalar(args.gamma, b),
    )?;
    let trace = simulate_scalar(&mut mrac, input, args.dt, args.t_end)?;
    serde_json::to_writer(&mut *out, &trace)?;
    writeln!(out)?;
    Ok(())
}
