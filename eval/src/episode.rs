//! One episode's figures, state by state, as a run reports them: its return, steps, collisions
//! and clearances, and the PDP error against the user's target over what the user judges.

use auc_domains::Watches;
use auc_ipc::message::SimState;
use auc_users::TargetTrajectory;
use auc_users::node::Perception;
use serde::Serialize;

/// What one state showed: its time, the applied PDPs and the measured PDPs.
pub type Shown = (f64, Vec<f64>, Vec<f64>);

/// What one episode gave, every figure fixed by the seed.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EpisodeResult {
    /// Episode index.
    pub episode: u32,
    /// The reference version it was flown with.
    pub reference_version: u64,
    /// Feedback items the learner took in about it (its tally).
    pub feedback: u64,
    /// RMS gap between the PDPs the user judged (the swarm's as applied, a DMC task's velocity
    /// as the user perceives it: measured, averaged over half a second) and its target, over
    /// the episode from its settling time on, each PDP in units of its range.
    pub pdp_error: f64,
    /// Return under the domain's reward.
    pub episode_return: f64,
    /// Control steps.
    pub steps: u32,
    /// Colliding pair-steps.
    pub collisions: u64,
    /// Closest drone–drone clearance (m).
    pub min_agent_clearance: f64,
    /// Closest drone–obstacle clearance (m).
    pub min_obstacle_clearance: f64,
}

/// How a user's target judges an episode: what the user watches, and from when.
#[derive(Debug, Clone)]
pub struct Judge {
    /// The user's target.
    pub user: TargetTrajectory,
    /// The PDPs as applied (the swarm) or as measured and perceived (the DMC tasks).
    pub watches: Watches,
    /// Episode time before which the user does not judge (s).
    pub settle: f64,
}

impl Judge {
    /// The PDP error of states `shown`, `perceived` their measured PDPs as the user perceived
    /// them: [`TargetTrajectory::error`] over the states from the settling time on.
    pub fn error(&self, shown: &[Shown], perceived: &[Vec<f64>]) -> f64 {
        let judged = shown
            .iter()
            .zip(perceived)
            .filter(|((t, ..), _)| *t >= self.settle);
        let times: Vec<f64> = judged.clone().map(|((t, ..), _)| *t).collect();
        let judged: Vec<Vec<f64>> = judged
            .map(|((_, applied, _), perceived)| match self.watches {
                Watches::Applied => applied.clone(),
                Watches::Measured => perceived.clone(),
            })
            .collect();
        self.user.error(&times, &judged)
    }
}

impl Judge {
    /// The PDP error of an episode whose judged PDPs were `judged` (episode time, values): the
    /// applied PDPs as they are, measured ones as the user perceives them ([`Perception`]) —
    /// how a baseline's evaluation episode is judged, by the same rule as AUC's.
    pub fn error_of(&self, judged: &[(f64, Vec<f64>)]) -> f64 {
        let mut perception = Perception::default();
        let shown: Vec<Shown> = judged
            .iter()
            .map(|(t, p)| (*t, p.clone(), p.clone()))
            .collect();
        let perceived: Vec<Vec<f64>> = judged.iter().map(|(t, p)| perception.see(*t, p)).collect();
        self.error(&shown, &perceived)
    }
}

/// An episode under way: its figures so far and what its states showed.
#[derive(Debug, Clone)]
pub struct EpisodeRecord {
    result: EpisodeResult,
    shown: Vec<Shown>,
    perceived: Vec<Vec<f64>>,
    perception: Perception,
}

impl EpisodeRecord {
    /// Episode `episode`, flown with reference version `reference_version`, before its first
    /// state.
    pub fn new(episode: u32, reference_version: u64) -> Self {
        Self {
            result: EpisodeResult {
                episode,
                reference_version,
                feedback: 0,
                pdp_error: 0.0,
                episode_return: 0.0,
                steps: 0,
                collisions: 0,
                min_agent_clearance: f64::INFINITY,
                min_obstacle_clearance: f64::INFINITY,
            },
            shown: Vec::new(),
            perceived: Vec::new(),
            perception: Perception::default(),
        }
    }

    /// The figures so far.
    pub fn result(&self) -> &EpisodeResult {
        &self.result
    }

    /// The figures, to complete (the feedback the learner tallied).
    pub fn result_mut(&mut self) -> &mut EpisodeResult {
        &mut self.result
    }

    /// Takes in the episode's next state (each once, in order); at its last (`done`) the PDP
    /// error is `judge`'s.
    pub fn see(&mut self, s: &SimState, judge: &Judge) {
        if s.step == 0 {
            self.perception = Perception::default();
        }
        self.shown.push((
            s.time,
            s.applied_pdps().to_vec(),
            s.measured_pdps().to_vec(),
        ));
        self.perceived
            .push(self.perception.see(s.time, s.measured_pdps()));
        let r = &mut self.result;
        if s.step > 0 {
            r.steps = s.step;
            r.episode_return += s.reward;
            r.collisions += u64::from(s.collisions);
            r.min_agent_clearance = r.min_agent_clearance.min(s.min_agent_distance);
            r.min_obstacle_clearance = r.min_obstacle_clearance.min(s.min_obstacle_distance);
        }
        if s.done == 1 {
            r.pdp_error = judge.error(&self.shown, &self.perceived);
        }
    }

    /// What the states showed so far, taken out.
    pub fn take_shown(&mut self) -> Vec<Shown> {
        std::mem::take(&mut self.shown)
    }

    /// The figures.
    pub fn into_result(self) -> EpisodeResult {
        self.result
    }
}

#[cfg(test)]
mod tests {
    use auc_domains::Domain;

    use super::*;

    #[test]
    fn a_baselines_judged_states_are_judged_as_auc_s_episodes_are() {
        let domain = Domain::WALKER_WALK;
        let specs = domain.pdps(1);
        let user = TargetTrajectory::generate(3, &specs, &domain.wish(&specs), 20.0).unwrap();
        let judged: Vec<(f64, Vec<f64>)> = (0..400)
            .map(|k| {
                let t = k as f64 * 0.05;
                (t, vec![1.0 + (t * 3.0).sin()])
            })
            .collect();
        for watches in [Watches::Applied, Watches::Measured] {
            let judge = Judge {
                user: user.clone(),
                watches,
                settle: 3.0,
            };
            // The record AUC's driver keeps, fed the same states.
            let mut perception = Perception::default();
            let shown: Vec<Shown> = judged
                .iter()
                .map(|(t, p)| (*t, p.clone(), p.clone()))
                .collect();
            let perceived: Vec<Vec<f64>> =
                judged.iter().map(|(t, p)| perception.see(*t, p)).collect();
            assert_eq!(judge.error_of(&judged), judge.error(&shown, &perceived));
        }
        // Perception smooths what is measured: the errors differ, the applied one is the raw.
        let applied = Judge {
            user: user.clone(),
            watches: Watches::Applied,
            settle: 3.0,
        };
        let measured = Judge {
            user: user.clone(),
            watches: Watches::Measured,
            settle: 3.0,
        };
        assert_ne!(applied.error_of(&judged), measured.error_of(&judged));
        let after: Vec<&(f64, Vec<f64>)> = judged.iter().filter(|(t, _)| *t >= 3.0).collect();
        let times: Vec<f64> = after.iter().map(|s| s.0).collect();
        let rows: Vec<Vec<f64>> = after.iter().map(|s| s.1.clone()).collect();
        assert_eq!(applied.error_of(&judged), user.error(&times, &rows));
    }
}
