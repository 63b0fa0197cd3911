//! The discretised time-varying reference (thesis §3.1, "Asymptotic tracking with time-varying
//! reference model"): the learned PDP trajectory is cut into segments, each longer than the
//! closed loop's transient, and held constant over each, so that the adaptive loop tracks a
//! sequence of constant reference models.

use serde::Serialize;

use crate::ControllerError;

/// One piece of the schedule.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ReferenceSegment {
    /// Start (s).
    pub start: f64,
    /// End (s).
    pub end: f64,
    /// The PDP vector held over the segment: the trajectory's mean over it.
    pub pdps: Vec<f64>,
}

/// Cuts a trajectory (`times` ascending, `values[k]` the PDP vector at `times[k]`) into
/// segments of at least `min_duration` seconds: a new segment starts once the current one is
/// long enough and the trajectory has moved more than `tolerance` (in any PDP) from the
/// segment's start. Each segment holds the trajectory's mean over it.
///
/// # Errors
/// [`ControllerError::Trajectory`] for an empty or unsorted trajectory or rows of different
/// widths, [`ControllerError::Setting`] for a non-positive `min_duration`.
pub fn piecewise_constant(
    times: &[f64],
    values: &[Vec<f64>],
    min_duration: f64,
    tolerance: f64,
) -> Result<Vec<ReferenceSegment>, ControllerError> {
    if times.is_empty() || times.len() != values.len() {
        return Err(ControllerError::Trajectory(
            "the trajectory needs as many rows as times, at least one",
        ));
    }
    if times.windows(2).any(|w| w[1] <= w[0]) {
        return Err(ControllerError::Trajectory(
            "trajectory times must increase",
        ));
    }
    if min_duration.is_nan() || min_duration <= 0.0 {
        return Err(
            auc_ipc::SettingError::new("min_duration", min_duration, "must be positive").into(),
        );
    }
    let width = values[0].len();
    if values.iter().any(|v| v.len() != width) {
        return Err(ControllerError::Trajectory(
            "trajectory rows differ in width",
        ));
    }
    let mut cuts = vec![0usize];
    for k in 1..times.len() {
        let start = *cuts.last().unwrap_or(&0);
        let long_enough = times[k] - times[start] >= min_duration;
        let moved = values[k]
            .iter()
            .zip(&values[start])
            .any(|(a, b)| (a - b).abs() > tolerance);
        let room_left = times[times.len() - 1] - times[k] >= min_duration;
        if long_enough && moved && room_left {
            cuts.push(k);
        }
    }
    let mut segments = Vec::with_capacity(cuts.len());
    for (i, &start) in cuts.iter().enumerate() {
        let end = cuts.get(i + 1).copied().unwrap_or(times.len());
        let count = (end - start) as f64;
        let pdps = (0..width)
            .map(|d| values[start..end].iter().map(|v| v[d]).sum::<f64>() / count)
            .collect();
        let end_time = if end < times.len() {
            times[end]
        } else {
            times[times.len() - 1]
        };
        segments.push(ReferenceSegment {
            start: times[start],
            end: end_time,
            pdps,
        });
    }
    Ok(segments)
}

/// The segment that holds at time `t` (the first before the schedule starts, the last after it
/// ends).
pub fn segment_at(segments: &[ReferenceSegment], t: f64) -> Option<&ReferenceSegment> {
    segments
        .iter()
        .rev()
        .find(|s| s.start <= t)
        .or(segments.first())
}
