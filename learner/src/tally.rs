//! The learner node's tally: what it took in, per episode and source, and what it refused, by
//! reason. It is the one source of a run's feedback counts (acknowledgements are for the
//! senders' display); the node keeps it in its state file, so a restarted learner goes on
//! counting where the one that died stopped, and the items it took in are counted from the
//! feedback log itself.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Feedback messages refused, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RefusedFeedback {
    /// Failed a message check: another run, a time outside the episode, no PDP or one the
    /// domain lacks, an unknown code, a value that is not finite or is out of its range.
    pub malformed: u64,
    /// Passed the checks, but the learner could not use what it says.
    pub unusable: u64,
    /// Over the rate limit: its source, or every source together, sent more than the
    /// `feedback_*` settings allow.
    pub rate_limited: u64,
}

impl RefusedFeedback {
    /// Every refusal.
    pub fn total(&self) -> u64 {
        self.malformed + self.unusable + self.rate_limited
    }
}

/// What the learner node took in and refused over a run.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedbackTally {
    /// Items taken in (logged and fitted), per episode they were about, per source.
    pub accepted: BTreeMap<u32, BTreeMap<u64, u64>>,
    /// Messages already handled (a sender repeating what a restarted learner may have
    /// missed): answered, not counted again.
    pub duplicates: u64,
    /// End-of-episode words taken.
    pub episode_ends: u64,
    /// Messages a restarted node left for their sender to send again: they came after a gap
    /// in that source's sequence, ahead of the messages the sender sends again to a new node.
    #[serde(default)]
    pub held_back: u64,
    /// Feedback refused, by reason.
    pub refused: RefusedFeedback,
    /// Simulator states refused (failed their checks).
    pub refused_states: u64,
}

impl FeedbackTally {
    /// Counts one item of `source` about `episode` as taken in.
    pub fn accept(&mut self, episode: u32, source: u64) {
        *self
            .accepted
            .entry(episode)
            .or_default()
            .entry(source)
            .or_default() += 1;
    }

    /// Items taken in about `episode`, over every source.
    pub fn accepted_in(&self, episode: u32) -> u64 {
        self.accepted.get(&episode).map_or(0, |s| s.values().sum())
    }

    /// Items taken in over the run, per source.
    pub fn accepted_by_source(&self) -> BTreeMap<u64, u64> {
        let mut out = BTreeMap::new();
        for per_source in self.accepted.values() {
            for (&source, &n) in per_source {
                *out.entry(source).or_insert(0) += n;
            }
        }
        out
    }

    /// Items taken in over the run.
    pub fn accepted_total(&self) -> u64 {
        self.accepted.values().flat_map(|s| s.values()).sum()
    }
}
