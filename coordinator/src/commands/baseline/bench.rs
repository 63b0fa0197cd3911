//! `auc bench baselines`: what a step of each baseline costs, beside plain SAC.

use super::*;

/// The figures of `auc bench baselines`.
#[derive(Debug, Clone, Serialize)]
struct BenchFigures {
    domain: String,
    seed_steps: u64,
    unsup_steps: u64,
    /// Plain SAC: ms per step (update and acting) after the seed steps.
    sac_ms_per_step: f64,
    /// PEBBLE's pre-training: ms per step (k-NN reward, update and acting).
    pretraining_ms_per_step: f64,
    /// Of which the k-NN state entropy.
    knn_ms_per_step: f64,
    /// Pre-training step over plain SAC step (the bound: 2).
    pretraining_over_sac: f64,
    rounds: u64,
    per_round: usize,
    /// Seconds per feedback round: selection, labelling and reward learning.
    reward_learning_s_per_round: f64,
    /// Seconds per relabelling of the whole buffer, and its size at the last one.
    relabelling_s: f64,
    relabelled_transitions: usize,
    /// The whole split of the PEBBLE run.
    split_s: TimeSplit,
}

/// Runs `auc bench baselines`.
///
/// # Errors
/// An unknown domain; a failure in training.
pub fn bench(
    config: &AucConfig,
    domain: &str,
    unsup_steps: u64,
    rounds: u64,
    per_round: usize,
    json: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    let mut env = user_biased(config, domain, 0)?;
    let (obs, act) = (env.observation_dim(), env.action_dim());
    let seed_steps = 1000;
    let pretrained = seed_steps + unsup_steps;
    let schedule = PbrlConfig {
        seed_steps,
        unsup_steps,
        per_round,
        feedback_budget: rounds * per_round as u64,
        interact: 1000,
        ..PbrlConfig::default()
    };
    let per_step = |run: &Pbrl, updates: u64, parts: f64| -> f64 {
        let split = run.time_split();
        1000.0 * (parts + split.acting * updates as f64 / run.progress().env_steps as f64)
            / updates as f64
    };
    let nothing = &mut |_: &EpisodeLog, _: &Pbrl| Ok(());

    let mut sac = Pbrl::new(
        PbrlConfig {
            method: Method::Sac,
            ..schedule.clone()
        },
        obs,
        act,
    )?;
    sac.train(&mut env, pretrained, nothing)?;
    let sac_ms = per_step(&sac, unsup_steps, sac.time_split().sac_updates);

    let mut pebble = Pbrl::new(schedule, obs, act)?;
    pebble.train(&mut env, pretrained, nothing)?;
    let pre = pebble.time_split();
    let pre_ms = per_step(&pebble, unsup_steps, pre.sac_updates + pre.knn_entropy);
    pebble.train(&mut env, pretrained + rounds * 1000, nothing)?;
    let split = pebble.time_split();
    let held = pebble.progress().rounds.max(1);
    let figures = BenchFigures {
        domain: domain.to_string(),
        seed_steps,
        unsup_steps,
        sac_ms_per_step: sac_ms,
        pretraining_ms_per_step: pre_ms,
        knn_ms_per_step: 1000.0 * pre.knn_entropy / unsup_steps.max(1) as f64,
        pretraining_over_sac: pre_ms / sac_ms,
        rounds: pebble.progress().rounds,
        per_round,
        reward_learning_s_per_round: split.reward_learning / held as f64,
        relabelling_s: split.relabelling / held as f64,
        relabelled_transitions: pebble.agent().buffer_len(),
        split_s: split,
    };
    writeln!(
        out,
        "{domain}: SAC {:.1} ms/step; PEBBLE pre-training {:.1} ms/step ({:.2}× SAC; k-NN {:.1} \
         ms over a buffer of up to {pretrained}); per feedback round of {per_round} queries: \
         reward learning {:.1} s, relabelling {} transitions {:.2} s",
        figures.sac_ms_per_step,
        figures.pretraining_ms_per_step,
        figures.pretraining_over_sac,
        figures.knn_ms_per_step,
        figures.reward_learning_s_per_round,
        figures.relabelled_transitions,
        figures.relabelling_s
    )?;
    writeln!(out, "split (s): {:?}", figures.split_s)?;
    if let Some(path) = json {
        write_json(path, &figures)?;
    }
    Ok(())
}
