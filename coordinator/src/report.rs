//! The run report's plots: small hand-written SVGs, one per PDP.

use auc_ipc::PdpSpec;
use auc_ipc::message::Reference;
use auc_users::TargetTrajectory;

/// What one state showed: its time, the applied PDPs and the measured PDPs.
pub type Shown = (f64, Vec<f64>, Vec<f64>);

const WIDTH: f64 = 640.0;
const HEIGHT: f64 = 220.0;
const MARGIN: f64 = 40.0;

/// PDP `i` over the last episode: the user's target, the reference (mean ± 2σ), and the applied
/// and measured values at each state `(time, applied, measured)`.
pub fn pdp_plot(
    spec: &PdpSpec,
    i: usize,
    user: &TargetTrajectory,
    reference: &Reference,
    shown: &[Shown],
) -> String {
    let t_end = shown.last().map_or(user.duration(), |s| s.0).max(1e-9);
    let (lo, hi) = (spec.low, spec.high);
    let x = |t: f64| MARGIN + (t / t_end).clamp(0.0, 1.0) * (WIDTH - 2.0 * MARGIN);
    let y = |v: f64| {
        let u = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
        HEIGHT - MARGIN + u * (2.0 * MARGIN - HEIGHT)
    };
    let line = |points: Vec<(f64, f64)>, colour: &str, width: f64| {
        let path: Vec<String> = points
            .iter()
            .map(|(t, v)| format!("{:.1},{:.1}", x(*t), y(*v)))
            .collect();
        format!(
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"{width}\" points=\"{}\"/>\n",
            path.join(" ")
        )
    };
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
    let mut band: Vec<String> = knots
        .iter()
        .map(|(t, m, s)| format!("{:.1},{:.1}", x(*t), y(m + s)))
        .collect();
    band.extend(
        knots
            .iter()
            .rev()
            .map(|(t, m, s)| format!("{:.1},{:.1}", x(*t), y(m - s))),
    );
    let mut svg = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{WIDTH}\" height=\"{HEIGHT}\" \
         font-family=\"sans-serif\" font-size=\"11\">\n\
         <rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n\
         <text x=\"{MARGIN}\" y=\"16\">{} ({})</text>\n\
         <line x1=\"{MARGIN}\" y1=\"{b:.1}\" x2=\"{r:.1}\" y2=\"{b:.1}\" stroke=\"#999\"/>\n\
         <line x1=\"{MARGIN}\" y1=\"{MARGIN}\" x2=\"{MARGIN}\" y2=\"{b:.1}\" stroke=\"#999\"/>\n\
         <text x=\"4\" y=\"{b:.1}\">{lo}</text>\n<text x=\"4\" y=\"{MARGIN}\">{hi}</text>\n\
         <text x=\"{r:.1}\" y=\"{t:.1}\" text-anchor=\"end\">{t_end:.1} s</text>\n",
        spec.name,
        spec.unit,
        b = HEIGHT - MARGIN,
        r = WIDTH - MARGIN,
        t = HEIGHT - MARGIN + 14.0,
    );
    if !band.is_empty() {
        svg.push_str(&format!(
            "<polygon fill=\"#3b78c2\" fill-opacity=\"0.2\" stroke=\"none\" points=\"{}\"/>\n",
            band.join(" ")
        ));
    }
    svg.push_str(&line(
        knots.iter().map(|(t, m, _)| (*t, *m)).collect(),
        "#3b78c2",
        1.5,
    ));
    svg.push_str(&line(
        shown.iter().map(|s| (s.0, s.2[i])).collect(),
        "#888",
        1.0,
    ));
    svg.push_str(&line(
        shown.iter().map(|s| (s.0, s.1[i])).collect(),
        "#e08a1e",
        1.5,
    ));
    svg.push_str(&line(
        shown.iter().map(|s| (s.0, user.at(s.0)[i])).collect(),
        "black",
        1.5,
    ));
    svg.push_str("</svg>\n");
    svg
}
