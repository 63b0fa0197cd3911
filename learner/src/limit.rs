//! The feedback rate limit: token buckets in episode time, one per source and one over every
//! source together, so a flood — from one sender, or from many processes that each say one
//! thing — costs a check per message, never a fit.
//!
//! Each bucket holds at most `burst` tokens and gains `rate` tokens per second of episode time,
//! and is full again at the start of a later episode; an item is taken in only when its
//! source's bucket and the common one each hold a token, and then takes one from each. The
//! clock is the moment the item says it is about (episode, time), and it never goes back: an
//! item about an earlier moment than one already seen refills nothing, so a flood that
//! alternates between two moments gets no more than one about a single moment, and one that
//! names ever later episodes gets one burst. Everything depends on the items alone, in the
//! order they are taken, so a run is the same however its processes are scheduled, and a
//! restarted learner rebuilds the limit exactly from its log.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Slack on a whole token: clocks are sums of floating-point times, and `4 × 0.25 s` may come
/// out a hair under one token.
const SLACK: f64 = 1e-9;

/// The limit's settings (the learner's `feedback_*` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitSettings {
    /// Tokens a source's bucket holds at most (items it may send at once).
    pub burst: f64,
    /// Tokens a source's bucket gains per second of episode time.
    pub rate: f64,
    /// Tokens the common bucket holds at most.
    pub burst_all: f64,
    /// Tokens the common bucket gains per second of episode time.
    pub rate_all: f64,
}

/// A moment of the run: an episode and a time in it (s).
pub type Moment = (u32, f64);

/// One bucket: its tokens as of `clock` (none yet: full).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Bucket {
    /// Tokens as of the clock.
    pub tokens: f64,
    /// The latest moment seen; `None` before the first item.
    pub clock: Option<Moment>,
}

impl Bucket {
    /// The bucket at moment `at` (the later of it and the bucket's own clock), refilled.
    fn at(self, at: Moment, burst: f64, rate: f64) -> Self {
        let tokens = match self.clock {
            Some(last) if at.0 < last.0 || (at.0 == last.0 && at.1 <= last.1) => return self,
            Some(last) if at.0 == last.0 => (self.tokens + rate * (at.1 - last.1)).min(burst),
            _ => burst,
        };
        Self {
            tokens,
            clock: Some(at),
        }
    }
}

/// What the limit holds: a bucket per source and the common one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LimitState {
    /// Per source.
    pub sources: BTreeMap<u64, Bucket>,
    /// Over every source.
    pub all: Bucket,
}

/// The rate limit.
#[derive(Debug, Clone, PartialEq)]
pub struct RateLimit {
    settings: LimitSettings,
    state: LimitState,
}

impl RateLimit {
    /// A limit with full buckets.
    pub fn new(settings: LimitSettings) -> Self {
        Self {
            settings,
            state: LimitState::default(),
        }
    }

    /// A limit that goes on from `state` (a restarted learner's).
    pub fn resume(settings: LimitSettings, state: LimitState) -> Self {
        Self { settings, state }
    }

    /// What it holds now.
    pub fn state(&self) -> &LimitState {
        &self.state
    }

    /// Whether an item of `source` about moment `at` may be taken in; if so, it takes its
    /// tokens. Either way the buckets move on to `at`.
    pub fn admit(&mut self, source: u64, at: Moment) -> bool {
        let s = self.settings;
        let mine = self
            .state
            .sources
            .get(&source)
            .copied()
            .unwrap_or_default()
            .at(at, s.burst, s.rate);
        let all = self.state.all.at(at, s.burst_all, s.rate_all);
        let admitted = mine.tokens >= 1.0 - SLACK && all.tokens >= 1.0 - SLACK;
        let take = if admitted { 1.0 } else { 0.0 };
        self.state.sources.insert(
            source,
            Bucket {
                tokens: (mine.tokens - take).max(0.0),
                ..mine
            },
        );
        self.state.all = Bucket {
            tokens: (all.tokens - take).max(0.0),
            ..all
        };
        admitted
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limit() -> RateLimit {
        RateLimit::new(LimitSettings {
            burst: 2.0,
            rate: 4.0,
            burst_all: 3.0,
            rate_all: 6.0,
        })
    }

    #[test]
    fn a_burst_then_one_per_token_interval() {
        let mut l = limit();
        let taken: Vec<bool> = [1.0, 1.0, 1.0, 1.1, 1.25, 1.5, 1.5]
            .iter()
            .map(|&t| l.admit(7, (0, t)))
            .collect();
        // Two at once, then empty; 0.25 s refills one token (rate 4), 0.1 s does not.
        assert_eq!(taken, [true, true, false, false, true, true, false]);
    }

    #[test]
    fn a_flood_alternating_between_two_moments_gets_no_more_than_one_moment() {
        let mut l = limit();
        let taken = (0..1000)
            .filter(|k| l.admit(7, (0, if k % 2 == 0 { 3.0 } else { 5.0 })))
            .count();
        // The burst at 3 s, what the move to 5 s refills (capped at the burst), then nothing:
        // the clock stays at 5 s.
        assert_eq!(taken, 3);
        let mut l = limit();
        let taken = (0..1000).filter(|_| l.admit(7, (0, 5.0))).count();
        assert_eq!(taken, 2);
        // Ever later episodes: a full bucket once each, but a flood about earlier ones after
        // them gets nothing.
        let taken = (0..1000).filter(|_| l.admit(7, (1, 0.0))).count();
        assert_eq!(taken, 2);
        let taken = (0..1000)
            .filter(|&k| l.admit(7, (0, k as f64 * 0.01)))
            .count();
        assert_eq!(taken, 0);
    }

    #[test]
    fn many_sources_together_are_held_by_the_common_bucket() {
        let mut l = limit();
        let taken = (0..50u64).filter(|&s| l.admit(s, (2, 6.0))).count();
        assert_eq!(taken, 3);
        // The common bucket refills at its own rate: 0.5 s later, three more (of many).
        let taken = (50..100u64).filter(|&s| l.admit(s, (2, 6.5))).count();
        assert_eq!(taken, 3);
    }

    #[test]
    fn a_resumed_limit_goes_on_as_the_one_it_was_taken_from() {
        let mut a = limit();
        let moments = [0.5, 0.5, 0.6, 1.0, 4.0, 4.0, 4.0, 4.1, 9.0].map(|t| (0, t));
        for &t in &moments[..4] {
            a.admit(1, t);
        }
        let text = serde_json::to_string(a.state()).unwrap();
        let mut b = RateLimit::resume(a.settings, serde_json::from_str(&text).unwrap());
        for &t in &moments[4..] {
            assert_eq!(a.admit(1, t), b.admit(1, t));
        }
        assert_eq!(a, b);
    }
}
