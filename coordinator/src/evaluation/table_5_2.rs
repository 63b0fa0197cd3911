//! Table 5.2: what AUC's whole-trajectory feedback is worth — AUC as in Table 5.1 beside the
//! ablation whose user, after the first episode, is shown random segments of the initial
//! behaviour (the baselines' segment length) instead of each episode flown, and gives its
//! partial feedback about them; both counted until the behaviour flying AUC's reference is within
//! the tolerance.

use auc_eval::table::Thesis;

use super::MethodId;
use super::table_5_1::row;

/// The table's rows.
pub const METHODS: [MethodId; 2] = [MethodId::Auc, MethodId::AucSegments];

/// The thesis's figures: Table 5.1's AUC row, and Table 5.2's (drone swarm, walker-walk,
/// cheetah-run, quadruped-walk).
pub fn thesis() -> Thesis {
    [
        ("AUC", row([180.9, 59.2, 160.3, 302.3])),
        (
            "AUC, segments of the initial behaviour",
            row([403.2, 129.2, 281.1, 509.3]),
        ),
    ]
    .into_iter()
    .collect()
}

/// The caption.
pub fn caption(budget: &str) -> String {
    format!(
        "Feedback samples AUC needs to bring the behaviour within the tolerance τ of the user's \
         target (mean over the users that reached it; `> F`: no user did within the budget): \
         its user judging each episode flown, and judging instead random segments of the \
         initial behaviour (10 PDP steps on the swarm, 50 control steps on the DMC tasks, as \
         many as fill an episode). Simulated users, seeded: the thesis's human-study data is \
         not available. Budget: `{budget}`{}.",
        match budget {
            "quick" => " (one user, a few episodes: most cells are over budget)",
            _ => "",
        }
    )
}
