//! Table 5.1: the feedback each method needs to bring the robot to the user's target — AUC's
//! samples (whole episodes judged, partial feedback), the PbRL baselines' queries, and the SAC
//! reference's environment steps on the biased return itself.

use auc_eval::table::Thesis;
use auc_sim::Domain;

use super::MethodId;
use super::budget::Budget;

/// The table's rows.
pub const METHODS: [MethodId; 6] = [
    MethodId::Auc,
    MethodId::AucSafety,
    MethodId::Mrn,
    MethodId::Surf,
    MethodId::Pebble,
    MethodId::SacUser,
];

/// The thesis's Table 5.1 (feedback needed; drone swarm, walker-walk, cheetah-run,
/// quadruped-walk).
pub fn thesis() -> Thesis {
    [
        ("AUC", row([180.9, 59.2, 160.3, 302.3])),
        ("MRN", row([1003.3, 182.1, 242.5, 692.2])),
        ("SURF", row([1209.2, 559.29, 501.4, 992.1])),
        ("PEBBLE", row([1210.3, 602.4, 890.3, 1030.1])),
    ]
    .into_iter()
    .collect()
}

/// A row of the thesis's figures: drone swarm, walker-walk, cheetah-run, quadruped-walk.
pub fn row(values: [f64; 4]) -> std::collections::BTreeMap<&'static str, f64> {
    [
        "drone-swarm",
        "walker-walk",
        "cheetah-run",
        "quadruped-walk",
    ]
    .into_iter()
    .zip(values)
    .collect()
}

/// The caption.
pub fn caption(budget: Budget) -> String {
    // SURF's rule is one for every domain.
    let (epochs, kept) = budget.on(Domain::WALKER_WALK).surf;
    let surf = format!(
        "SURF with {epochs} reward-learning epochs a round and {kept} unlabelled pairs per \
         labelled one, not its paper's 1000 and 100"
    );
    format!(
        "Feedback needed to bring the behaviour within the tolerance τ of the user's target \
         (mean over the users that reached it; `> F`: no user did within the budget, F the most \
         feedback any used; `(n over)`: n users did not). AUC counts feedback samples (one \
         intervention at one moment, however many PDPs it names), the PbRL baselines the \
         queries asked of B-Pref's oracle teacher judging the return biased toward the user, \
         the SAC reference environment steps of SAC on that biased return itself (no teacher); \
         on the swarm, AUC flies behind its shield, and AUC with the thesis's safety term (§5.1) in the \
         shield's place is a row of its own. \
         Simulated users, seeded: the thesis's human-study data is not available. Budget: \
         `{}`{}.",
        budget.name(),
        match budget {
            Budget::Quick => format!(
                " (one user, a few episodes or a thousand steps: most cells are over budget; \
                 {surf})"
            ),
            Budget::Standard => format!(
                " ({surf}: an epoch passes over every labelled pair, and this budget asks 2000)"
            ),
            Budget::Full => String::new(),
        }
    )
}
