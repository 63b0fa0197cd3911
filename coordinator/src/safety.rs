//! The safety model as the learner sees it: `p_safe` at recorded swarm states becomes the
//! learner's safety term (the glue between `controller` and `learner`, which do not know each
//! other).

use auc_controller::safety::SafetyModel;
use auc_learner::SafetyTerm;

/// The learner's safety term `λ Σ max(ε, |p − p_safe|)` anchored at recorded
/// `(time, observation)` states, `p_safe` given there for every PDP by `model`.
///
/// # Errors
/// An observation the model cannot read.
pub fn safety_term(
    model: &SafetyModel,
    states: &[(f64, Vec<f64>)],
    lambda: f64,
    epsilon: f64,
) -> anyhow::Result<SafetyTerm> {
    Ok(SafetyTerm {
        lambda,
        epsilon,
        anchors: model.anchors(states)?,
    })
}
