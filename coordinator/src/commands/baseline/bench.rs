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

/// The figures of `auc bench reward`.
#[derive(Debug, Clone, Serialize)]
struct RewardFigures {
    /// Input features per step, steps per segment, labelled pairs.
    dim: usize,
    steps: usize,
    pairs: usize,
    /// PEBBLE's (and MRN's) reward learning: seconds per epoch over the labelled pairs.
    epoch_s: f64,
    /// SURF's: seconds per iteration (a minibatch of labelled pairs and `μ` times as many
    /// unlabelled ones, per member), and the `μ` it used.
    surf_iteration_s: f64,
    surf_mu: usize,
    /// Relabelling: seconds for the members' mean reward of `relabel_rows` rows.
    relabel_s: f64,
    relabel_rows: usize,
}

/// Runs `auc bench reward`: B-Pref's reward ensemble (3 members, 3 × 256, LeakyReLU, tanh; Adam;
/// minibatches of 128) on random labelled pairs, for `scripts/bench_reward.py` to set beside
/// the same ensemble in PyTorch: an epoch of PEBBLE's learning, an iteration of SURF's, a
/// relabelling pass.
///
/// # Errors
/// A failure in the model.
pub fn reward(
    (dim, steps, pairs): (usize, usize, usize),
    epochs: usize,
    json: Option<&Path>,
    out: &mut dyn std::io::Write,
) -> anyhow::Result<()> {
    use auc_baselines::{Label, RewardConfig, RewardModel, SurfConfig};

    // Random features: the cost does not depend on what they hold.
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut segment = move |steps: usize| -> Vec<f32> {
        (0..steps * dim)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) as f32
            })
            .collect()
    };
    let config = RewardConfig {
        // Every epoch runs: none stops early on accuracy.
        stop_accuracy: 1.0,
        ..RewardConfig::default()
    };
    let labels = [Label::First, Label::Second];
    let mut labelled = |count: usize, steps: usize| -> Vec<(Vec<f32>, Vec<f32>, Label)> {
        (0..count)
            .map(|k| (segment(steps), segment(steps), labels[k % 2]))
            .collect()
    };

    let mut model = RewardModel::new(dim, config, 0)?;
    model.add(&labelled(pairs, steps))?;
    model.train_epoch()?;
    let started = Instant::now();
    for _ in 0..epochs {
        model.train_epoch()?;
    }
    let epoch_s = started.elapsed().as_secs_f64() / epochs.max(1) as f64;

    let rows = 100_000_usize.div_ceil(steps) * steps;
    // The first segment of each of `rows / steps` pairs: `rows` rows.
    let features: Vec<f32> = labelled(rows / steps, steps)
        .into_iter()
        .flat_map(|(a, _, _)| a)
        .collect();
    let started = Instant::now();
    let rewards = model.reward(&features)?;
    let relabel_s = started.elapsed().as_secs_f64();
    anyhow::ensure!(
        rewards.len() == rows,
        "relabelling gave {} rewards",
        rewards.len()
    );

    let surf = SurfConfig {
        reward_update: 1,
        ..SurfConfig::default()
    };
    let stored = steps + 2 * surf.window;
    let batch = config.batch_size;
    let mut semi = RewardModel::new(dim, config, 0)?;
    semi.add(&labelled(batch, stored))?;
    let unlabelled: Vec<(Vec<f32>, Vec<f32>)> = labelled(batch * surf.mu, stored)
        .into_iter()
        .map(|(a, b, _)| (a, b))
        .collect();
    semi.add_unlabelled(&unlabelled)?;
    // One labelled minibatch held: `reward_update` iterations a call.
    semi.semi_train(&surf, steps)?;
    let iterations = epochs.max(1);
    let started = Instant::now();
    semi.semi_train(
        &SurfConfig {
            reward_update: iterations,
            ..surf
        },
        steps,
    )?;
    let surf_iteration_s = started.elapsed().as_secs_f64() / iterations as f64;

    let figures = RewardFigures {
        dim,
        steps,
        pairs,
        epoch_s,
        surf_iteration_s,
        surf_mu: surf.mu,
        relabel_s,
        relabel_rows: rows,
    };
    writeln!(
        out,
        "reward ensemble (3 × 256, inputs {dim}, segments of {steps} steps, {} thread(s)): \
         PEBBLE epoch over {pairs} pairs {:.3} s; SURF iteration (128 labelled + {} unlabelled \
         pairs per member) {:.3} s; relabelling {rows} rows {:.3} s",
        std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "default".into()),
        figures.epoch_s,
        batch * surf.mu,
        figures.surf_iteration_s,
        figures.relabel_s
    )?;
    if let Some(path) = json {
        write_json(path, &figures)?;
    }
    Ok(())
}
