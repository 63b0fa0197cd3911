//! The plots (SVG, drawn with `plotters`): a run report's, one per PDP over the last episode; the
//! evaluation's, PDP error against feedback per domain.

use auc_ipc::PdpSpec;
use auc_ipc::message::Reference;
use auc_users::TargetTrajectory;
use plotters::prelude::*;

use crate::episode::Shown;

const SIZE: (u32, u32) = (640, 220);
/// A line's points: (time, value).
type Line = Vec<(f64, f64)>;
const BLUE: RGBColor = RGBColor(0x3b, 0x78, 0xc2);
const ORANGE: RGBColor = RGBColor(0xe0, 0x8a, 0x1e);
const GREY: RGBColor = RGBColor(0x88, 0x88, 0x88);

/// PDP `i` over the last episode: the user's target (black), the reference (blue, mean ± 2σ),
/// and the applied (orange) and measured (grey) values at each state `(time, applied,
/// measured)`.
///
/// # Errors
/// A drawing failure, named.
pub fn pdp_plot(
    spec: &PdpSpec,
    i: usize,
    user: &TargetTrajectory,
    reference: &Reference,
    shown: &[Shown],
) -> anyhow::Result<String> {
    let t_end = shown.last().map_or(user.duration(), |s| s.0).max(1e-9);
    let fail =
        |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing the plot of {}: {e}", spec.name);
    let knots: Vec<(f64, f64, f64)> = reference
        .times()
        .iter()
        .enumerate()
        .filter(|(_, t)| **t <= t_end)
        .map(|(k, t)| {
            let (m, v) = reference.knot(k);
            (*t, m[i], 2.0 * v[i].sqrt())
        })
        .collect();
    let clamp = |v: f64| v.clamp(spec.low, spec.high);
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("{} ({})", spec.name, spec.unit), ("sans-serif", 13))
            .margin(10)
            .x_label_area_size(24)
            .y_label_area_size(44)
            .build_cartesian_2d(0.0..t_end, spec.low..spec.high)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc("time (s)")
            .draw()
            .map_err(|e| fail(&e))?;
        if !knots.is_empty() {
            let mut band: Vec<(f64, f64)> =
                knots.iter().map(|(t, m, s)| (*t, clamp(m + s))).collect();
            band.extend(knots.iter().rev().map(|(t, m, s)| (*t, clamp(m - s))));
            chart
                .draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.2).filled())))
                .map_err(|e| fail(&e))?;
        }
        let lines: [(Line, RGBColor, u32); 4] = [
            (
                knots.iter().map(|(t, m, _)| (*t, clamp(*m))).collect(),
                BLUE,
                2,
            ),
            (
                shown.iter().map(|s| (s.0, clamp(s.2[i]))).collect(),
                GREY,
                1,
            ),
            (
                shown.iter().map(|s| (s.0, clamp(s.1[i]))).collect(),
                ORANGE,
                2,
            ),
            (
                shown
                    .iter()
                    .map(|s| (s.0, clamp(user.at(s.0)[i])))
                    .collect(),
                BLACK,
                2,
            ),
        ];
        for (points, colour, width) in lines {
            chart
                .draw_series(LineSeries::new(points, colour.stroke_width(width)))
                .map_err(|e| fail(&e))?;
        }
        root.present().map_err(|e| fail(&e))?;
    }
    Ok(svg)
}

/// A line of [`feedback_plot`]: its name and `(feedback, mean, min, max)` points.
pub type MethodCurve = (String, Vec<(f64, f64, f64, f64)>);

const PALETTE: [RGBColor; 6] = [
    BLUE,
    ORANGE,
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xbd),
    GREY,
];

/// PDP error against feedback used on one domain: one line per method (the mean over its
/// users, a band from the lowest to the highest), the tolerance `τ_d` dashed in black.
///
/// # Errors
/// A drawing failure, named.
pub fn feedback_plot(
    domain: &str,
    methods: &[MethodCurve],
    tolerance: f64,
    x_label: &str,
) -> anyhow::Result<String> {
    let fail = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {domain}'s plot: {e}");
    let x_end = methods
        .iter()
        .flat_map(|m| m.1.iter().map(|p| p.0))
        .fold(1.0, f64::max);
    let y_end = methods
        .iter()
        .flat_map(|m| m.1.iter().map(|p| p.3))
        .fold(tolerance * 2.0, f64::max)
        * 1.05;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 320)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(domain, ("sans-serif", 14))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..x_end, 0.0..y_end)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(x_label)
            .y_desc("PDP error (RMS, range units)")
            .draw()
            .map_err(|e| fail(&e))?;
        for ((name, points), colour) in methods.iter().zip(PALETTE.iter().cycle()) {
            if points.is_empty() {
                continue;
            }
            let mut band: Vec<(f64, f64)> = points.iter().map(|p| (p.0, p.3)).collect();
            band.extend(points.iter().rev().map(|p| (p.0, p.2)));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    band,
                    colour.mix(0.15).filled(),
                )))
                .map_err(|e| fail(&e))?;
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.0, p.1)),
                    colour.stroke_width(2),
                ))
                .map_err(|e| fail(&e))?
                .label(name.as_str())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2))
                });
        }
        chart
            .draw_series(DashedLineSeries::new(
                [(0.0, tolerance), (x_end, tolerance)],
                6,
                4,
                BLACK.stroke_width(1),
            ))
            .map_err(|e| fail(&e))?
            .label("tolerance")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK.stroke_width(1)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(GREY)
            .draw()
            .map_err(|e| fail(&e))?;
        root.present().map_err(|e| fail(&e))?;
    }
    Ok(svg)
}

/// One knot of [`prediction_plot`]: time, and per PDP the predicted mean, its variance and the
/// user's target.
pub type PredictedKnot = (f64, Vec<f64>, Vec<f64>, Vec<f64>);

/// The Fig. 5.2 view of one run: per PDP (a panel each, named `names[i]`), the user's target
/// (black) against the learner's predicted trajectory at the reference's knots (blue, mean ±
/// 2σ): `knots[k] = (time, mean, variance, target)`, each with a value per PDP.
///
/// # Errors
/// A drawing failure, named.
pub fn prediction_plot(
    title: &str,
    names: &[String],
    knots: &[PredictedKnot],
) -> anyhow::Result<String> {
    let fail = |e: &dyn std::fmt::Display| anyhow::anyhow!("drawing {title}'s prediction: {e}");
    let t_end = knots.last().map_or(1.0, |k| k.0).max(1e-9);
    let mut svg = String::new();
    {
        let height = 40 + 180 * names.len().max(1) as u32;
        let root = SVGBackend::with_string(&mut svg, (640, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let root = root
            .titled(title, ("sans-serif", 14))
            .map_err(|e| fail(&e))?;
        for (i, (panel, name)) in root
            .split_evenly((names.len().max(1), 1))
            .iter()
            .zip(names)
            .enumerate()
        {
            let band: Vec<(f64, f64, f64)> = knots
                .iter()
                .map(|(t, m, v, _)| (*t, m[i], 2.0 * v[i].max(0.0).sqrt()))
                .collect();
            let values = band
                .iter()
                .flat_map(|(_, m, s)| [m - s, m + s])
                .chain(knots.iter().map(|k| k.3[i]));
            let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
            let pad = ((hi - lo) * 0.05).max(1e-9);
            let mut chart = ChartBuilder::on(panel)
                .caption(name, ("sans-serif", 12))
                .margin(8)
                .x_label_area_size(22)
                .y_label_area_size(44)
                .build_cartesian_2d(0.0..t_end, (lo - pad)..(hi + pad))
                .map_err(|e| fail(&e))?;
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc("time (s)")
                .draw()
                .map_err(|e| fail(&e))?;
            let mut area: Vec<(f64, f64)> = band.iter().map(|(t, m, s)| (*t, m + s)).collect();
            area.extend(band.iter().rev().map(|(t, m, s)| (*t, m - s)));
            chart
                .draw_series(std::iter::once(Polygon::new(area, BLUE.mix(0.2).filled())))
                .map_err(|e| fail(&e))?;
            chart
                .draw_series(LineSeries::new(
                    band.iter().map(|(t, m, _)| (*t, *m)),
                    BLUE.stroke_width(2),
                ))
                .map_err(|e| fail(&e))?;
            chart
                .draw_series(LineSeries::new(
                    knots.iter().map(|k| (k.0, k.3[i])),
                    BLACK.stroke_width(2),
                ))
                .map_err(|e| fail(&e))?;
        }
        root.present().map_err(|e| fail(&e))?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use auc_domains::Domain;
    use auc_ipc::message::{MAX_KNOTS, MAX_PDPS};

    use super::*;

    #[test]
    fn a_plot_is_an_svg_naming_its_pdp_with_the_four_lines_and_the_band() {
        let domain = Domain::DRONE_SWARM;
        let specs = domain.pdps(4);
        let user = TargetTrajectory::generate(5, &specs, &domain.wish(&specs), 10.0).unwrap();
        let mut reference = Reference {
            run_id: 1,
            version: 1,
            knot_len: 3,
            pdp_len: specs.len() as u32,
            times: [0.0; MAX_KNOTS],
            mean: [[0.0; MAX_PDPS]; MAX_KNOTS],
            var: [[0.0; MAX_PDPS]; MAX_KNOTS],
        };
        for k in 0..3 {
            reference.times[k] = 5.0 * k as f64;
            for (i, spec) in specs.iter().enumerate() {
                reference.mean[k][i] = spec.default;
                reference.var[k][i] = 0.01;
            }
        }
        let defaults: Vec<f64> = specs.iter().map(|s| s.default).collect();
        let shown: Vec<Shown> = (0..=10)
            .map(|k| (f64::from(k), defaults.clone(), defaults.clone()))
            .collect();
        let svg = pdp_plot(&specs[0], 0, &user, &reference, &shown).unwrap();
        assert!(
            svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{svg}"
        );
        assert!(
            svg.contains(&format!("{} ({})", specs[0].name, specs[0].unit)),
            "the caption names the PDP"
        );
        // Target (black), reference (blue), applied (orange), measured (grey).
        for colour in ["#000000", "#3B78C2", "#E08A1E", "#888888"] {
            assert!(
                svg.lines()
                    .any(|l| l.starts_with("<polyline") && l.contains(colour)),
                "no line in {colour}"
            );
        }
        assert_eq!(svg.matches("<polygon").count(), 1, "the ± 2σ band");
    }
}
