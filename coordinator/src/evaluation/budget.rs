//! The evaluation's budgets: `quick` (what CI affords in minutes), `standard` (what the
//! development machine runs over days, every run within about two hours) and `full` (the
//! thesis's scale, B-Pref's step budgets, for a cluster).

use auc_sim::Domain;
use serde::{Deserialize, Serialize};

/// A budget's name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Budget {
    /// One user, a few episodes and at most two thousand steps: CI's check that every cell
    /// has a number or `> budget` (most are the latter).
    Quick,
    /// The committed results: AUC on ten users per domain at up to 1000 samples; the
    /// baselines at 100 000 steps and 2000 queries on five swarm users and two of each DMC
    /// task.
    Standard,
    /// Ten users, B-Pref's step budgets.
    Full,
}

/// What one run of a cell may use on one domain.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Budgets {
    /// AUC's users on the domain (when `--users` does not say).
    pub auc_users: usize,
    /// The baselines' users on the domain (the first of AUC's; when `--users` does not say).
    pub baseline_users: usize,
    /// AUC's feedback samples: a run stops at the first episode that starts with this many.
    pub auc_feedback: u64,
    /// AUC's episodes at most.
    pub auc_episodes: u32,
    /// A baseline's environment steps (and the SAC reference's).
    pub steps: u64,
    /// A baseline's queries.
    pub queries: u64,
    /// Queries per feedback round.
    pub per_round: usize,
    /// Environment steps between feedback rounds (and between the SAC reference's
    /// evaluations).
    pub interact: u64,
    /// Environment steps of the baselines' initial behaviour collected before the first
    /// query.
    pub before_first_query: u64,
    /// SURF's reward-learning epochs per round and unlabelled pairs kept per labelled one (its
    /// walker settings, 1000 and 100, in `full`; 6 and 10 in `quick` and `standard`, one rule
    /// for every domain).
    pub surf: (usize, usize),
}

impl Budget {
    /// Its name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Self::Quick => "quick",
            Self::Standard => "standard",
            Self::Full => "full",
        }
    }

    /// Its budgets on `domain`.
    pub fn on(self, domain: Domain) -> Budgets {
        let swarm = domain.is_swarm();
        // An episode: the swarm's 60 PDP steps (an action held for the safety task's repeat),
        // a DMC task's 1000 control steps.
        let episode = if swarm { 60 } else { 1000 };
        match self {
            Self::Quick => Budgets {
                auc_users: 1,
                baseline_users: 1,
                auc_feedback: 40,
                auc_episodes: if swarm { 5 } else { 3 },
                // Queries are cut from finished episodes: the first round after one.
                steps: if swarm { 600 } else { 2000 },
                queries: 20,
                per_round: 10,
                interact: if swarm { 120 } else { 500 },
                before_first_query: episode,
                surf: (6, 10),
            },
            Self::Standard => Budgets {
                auc_users: 10,
                baseline_users: if swarm { 5 } else { 2 },
                auc_feedback: 1000,
                auc_episodes: 400,
                steps: 100_000,
                queries: 2000,
                per_round: 100,
                interact: 5000,
                before_first_query: episode,
                // SURF's reward learning runs `reward_update` epochs over every labelled pair
                // each round, an update being 128 labelled and 512 unlabelled pairs of 60 steps
                // per member (4.9 s on one core on a DMC task): its walker setting, 1000, would
                // be 15 600 updates a round at 2000 queries. 6 puts 984 updates over the 20
                // rounds (a DMC cell in about two hours); its pool keeps 10 unlabelled pairs per
                // query (its configuration's default), not 100.
                surf: (6, 10),
            },
            Self::Full => Budgets {
                auc_users: 10,
                baseline_users: 10,
                auc_feedback: 2000,
                auc_episodes: 1000,
                steps: if domain == Domain::WALKER_WALK || swarm {
                    500_000
                } else {
                    1_000_000
                },
                queries: if swarm { 2000 } else { 1000 },
                per_round: 100,
                interact: if swarm { 5000 } else { 20_000 },
                before_first_query: episode,
                surf: (1000, 100),
            },
        }
    }
}
