//! SURF's semi-supervised reward learning (`../shared/PBRL.md` §4, after `SURF
//! reward_model.py`): the pool of unlabelled pairs, temporal cropping and the members' own
//! confident pseudo-labels.

use candle_core::{D, Tensor};
use rand::Rng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use auc_ipc::{SettingError, setting};

use super::{LearnReport, RewardModel, cross_entropy, tensor_error};
use crate::BaselineError;

/// SURF's settings (`../shared/PBRL.md` §4; the README's walker values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SurfConfig {
    /// τ: an unlabelled pair counts once the member's own preference is at least this sure.
    pub threshold: f64,
    /// μ: unlabelled pairs per labelled pair in a minibatch.
    pub mu: usize,
    /// λ: weight of the unlabelled loss.
    pub lambda: f64,
    /// Unlabelled pairs sampled per query asked.
    pub inv_label_ratio: usize,
    /// Steps kept on each side of the labelled segment (stored segments are `H + 2·window`).
    pub window: usize,
    /// Crop lengths are drawn from `H ± crop`.
    pub crop: usize,
    /// "Epochs" per round: `ceil(reward_update · labelled / batch)` iterations.
    pub reward_update: usize,
}

impl Default for SurfConfig {
    fn default() -> Self {
        Self {
            threshold: 0.99,
            mu: 4,
            lambda: 1.0,
            inv_label_ratio: 100,
            window: 5,
            crop: 5,
            reward_update: 1000,
        }
    }
}

impl SurfConfig {
    /// Checks the settings against the labelled segment length `h`.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] naming the setting.
    pub fn validate(&self, h: usize) -> Result<(), BaselineError> {
        if !(self.threshold > 0.5 && self.threshold <= 1.0) {
            return Err(
                SettingError::new("surf.threshold", self.threshold, "must be in (0.5, 1]").into(),
            );
        }
        setting::non_negative("surf.lambda", self.lambda)?;
        if self.crop >= h {
            return Err(SettingError::new(
                "surf.crop",
                self.crop,
                format!("must be shorter than the segment ({h} steps)"),
            )
            .into());
        }
        setting::at_least("surf.reward_update", self.reward_update, 1)?;
        Ok(())
    }
}

impl RewardModel {
    /// Unlabelled pairs held (SURF).
    pub fn unlabelled(&self) -> usize {
        self.unlabelled.len()
    }

    /// Adds unlabelled pairs (SURF's pool; the same ring-buffer capacity as the labelled one).
    ///
    /// # Errors
    /// [`BaselineError::Mismatch`] or [`BaselineError::NotFinite`] for malformed segments;
    /// nothing is added then.
    pub fn add_unlabelled(&mut self, pairs: &[(Vec<f32>, Vec<f32>)]) -> Result<(), BaselineError> {
        for (k, (a, b)) in pairs.iter().enumerate() {
            self.check_features(a)
                .and_then(|()| self.check_features(b))
                .map_err(|e| e.within(format!("unlabelled pair {k}")))?;
            if a.len() != b.len() {
                return Err(BaselineError::mismatch(
                    format!("unlabelled pair {k}: the second segment's features"),
                    a.len(),
                    b.len(),
                ));
            }
        }
        for pair in pairs {
            if self.unlabelled.len() < self.config.capacity {
                self.unlabelled.push(pair.clone());
            } else {
                self.unlabelled[self.next_unlabelled] = pair.clone();
            }
            self.next_unlabelled = (self.next_unlabelled + 1) % self.config.capacity;
        }
        Ok(())
    }

    /// SURF's semi-supervised reward learning (`semi_train_reward`): `ceil(reward_update ·
    /// labelled / batch)` iterations; per member and iteration a minibatch of labelled pairs
    /// and `μ` times as many unlabelled ones, both temporally cropped (one length per pair
    /// from `h ± crop`, independent starts), the labelled cross-entropy plus `λ` times the mean
    /// over the unlabelled minibatch of the cross-entropy against the member's own pseudo-label
    /// (the argmax of its preference on the uncropped central `h` steps, recomputed every
    /// iteration) where that preference is at least `τ` sure. Stored segments are `h + 2·window`
    /// steps. Returns the mean labelled accuracy of the last iteration.
    ///
    /// # Errors
    /// [`BaselineError::Setting`] for bad settings, [`BaselineError::Rule`] for no labelled
    /// pairs, [`BaselineError::Mismatch`] for stored segments that are not `h + 2·window` long;
    /// numerical failures.
    pub fn semi_train(
        &mut self,
        surf: &SurfConfig,
        h: usize,
    ) -> Result<LearnReport, BaselineError> {
        surf.validate(h)?;
        let n = self.pairs.len();
        if n == 0 {
            return Err(BaselineError::Rule("no labelled pairs to learn from"));
        }
        let stored = h + 2 * surf.window;
        let wrong = self
            .pairs
            .iter()
            .map(|p| p.first.len())
            .chain(self.unlabelled.iter().map(|p| p.0.len()))
            .find(|&len| len != stored * self.dim);
        if let Some(len) = wrong {
            return Err(BaselineError::mismatch(
                format!(
                    "stored segment steps for SURF (h {h} + 2·window {})",
                    surf.window
                ),
                stored,
                len / self.dim,
            ));
        }
        let batch = self.config.batch_size;
        let unlabelled_batch = batch * surf.mu;
        let iterations = (surf.reward_update * n).div_ceil(batch);
        let members = self.members.len();
        let mut labelled_order: Vec<Vec<usize>> = vec![Vec::new(); members];
        let mut unlabelled_order: Vec<Vec<usize>> = vec![Vec::new(); members];
        let mut report = LearnReport {
            epochs: 0,
            accuracy: 0.0,
        };
        for _ in 0..iterations {
            let mut losses = Vec::with_capacity(members);
            let (mut correct, mut hard) = (0usize, 0usize);
            for m in 0..members {
                let labelled = take(&mut labelled_order[m], n, batch, &mut self.rng);
                let mut segments: Vec<(&[f32], &[f32])> = labelled
                    .iter()
                    .map(|&i| (&self.pairs[i].first[..], &self.pairs[i].second[..]))
                    .collect();
                let unlabelled = if self.unlabelled.is_empty() || surf.lambda == 0.0 {
                    Vec::new()
                } else {
                    take(
                        &mut unlabelled_order[m],
                        self.unlabelled.len(),
                        unlabelled_batch,
                        &mut self.rng,
                    )
                };
                segments.extend(
                    unlabelled
                        .iter()
                        .map(|&i| (&self.unlabelled[i].0[..], &self.unlabelled[i].1[..])),
                );
                let masks = crop_masks(segments.len(), h, stored, surf.crop, &mut self.rng);
                let (cropped, central) = self
                    .segment_sums(m, &segments, &masks, surf.window, h)
                    .map_err(tensor_error)?;
                let lb = labelled.len();
                let target: Vec<f32> = labelled
                    .iter()
                    .flat_map(|&i| self.pairs[i].target)
                    .collect();
                let target =
                    Tensor::from_vec(target, (lb, 2), &self.device).map_err(tensor_error)?;
                let labelled_logits = cropped.narrow(0, 0, lb).map_err(tensor_error)?;
                let mut member_loss =
                    cross_entropy(&labelled_logits, &target).map_err(tensor_error)?;
                let (right, judged) = self.agreement(&labelled_logits, &labelled)?;
                correct += right;
                hard += judged;
                let ub = unlabelled.len();
                if ub > 0 {
                    let sums: Vec<f32> = central
                        .narrow(0, lb, ub)
                        .and_then(|t| t.flatten_all())
                        .and_then(|t| t.to_vec1())
                        .map_err(tensor_error)?;
                    let pseudo = pseudo_labels(&sums, surf.threshold);
                    let pseudo =
                        Tensor::from_vec(pseudo, (ub, 2), &self.device).map_err(tensor_error)?;
                    let logits = cropped.narrow(0, lb, ub).map_err(tensor_error)?;
                    // The mask rides in the target: a zero row contributes nothing, and the
                    // mean still counts it (SURF's denominator).
                    let unlabelled_loss = cross_entropy(&logits, &pseudo).map_err(tensor_error)?;
                    member_loss =
                        (member_loss + (unlabelled_loss * surf.lambda)?).map_err(tensor_error)?;
                }
                losses.push(member_loss);
            }
            self.descend(losses)?;
            report.epochs += 1;
            report.accuracy = if hard == 0 {
                1.0
            } else {
                correct as f64 / hard as f64
            };
        }
        Ok(report)
    }

    /// Member `m`'s summed rewards of each pair's segments: over the crop masks (`[P, 2]`, with
    /// gradients) and over the central `h` steps after `window` (`[P, 2]`, detached).
    fn segment_sums(
        &self,
        m: usize,
        pairs: &[(&[f32], &[f32])],
        masks: &[f32],
        window: usize,
        h: usize,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let p = pairs.len();
        let stored = pairs[0].0.len() / self.dim;
        let mut x = Vec::with_capacity(2 * p * stored * self.dim);
        for (a, b) in pairs {
            x.extend_from_slice(a);
            x.extend_from_slice(b);
        }
        let x = Tensor::from_vec(x, (2 * p * stored, self.dim), &self.device)?;
        let r = self.members[m]
            .forward(&x, false)?
            .reshape((p, 2, stored))?;
        let mask = Tensor::from_slice(masks, (p, 2, stored), &self.device)?;
        let cropped = (&r * mask)?.sum(D::Minus1)?;
        let central = r.detach().narrow(2, window, h)?.sum(D::Minus1)?;
        Ok((cropped, central))
    }
}

/// The next `count` indices of a permutation of `0..n`, reshuffled whenever it runs out.
fn take(order: &mut Vec<usize>, n: usize, count: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let count = count.min(n);
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        if order.is_empty() {
            *order = (0..n).collect();
            order.shuffle(rng);
        }
        let k = (count - out.len()).min(order.len());
        out.extend(order.drain(..k));
    }
    out
}

/// SURF's temporal crop (`get_cropping_mask`): per pair a length `L` from `h − crop ..= h +
/// crop` (at most the stored length) and for each segment an independent start in `0 ..=
/// stored − L`; `[P, 2, stored]` masks of ones over the windows.
fn crop_masks(
    pairs: usize,
    h: usize,
    stored: usize,
    crop: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let mut masks = vec![0.0f32; pairs * 2 * stored];
    for p in 0..pairs {
        let length = rng.random_range(h - crop..=(h + crop).min(stored));
        for s in 0..2 {
            let start = rng.random_range(0..=stored - length);
            let row = (2 * p + s) * stored;
            masks[row + start..row + start + length].fill(1.0);
        }
    }
    masks
}

/// SURF's pseudo-labels of unlabelled pairs from a member's summed rewards of each pair's two
/// segments (`[a₀, b₀, a₁, b₁, …]`): one-hot on the segment it prefers, or a zero row (the pair
/// counts for nothing) where its preference `σ(b − a)` is less sure than `threshold`.
fn pseudo_labels(sums: &[f32], threshold: f64) -> Vec<f32> {
    let mut pseudo = Vec::with_capacity(sums.len());
    for pair in sums.chunks_exact(2) {
        let (a, b) = (f64::from(pair[0]), f64::from(pair[1]));
        let p_second = 1.0 / (1.0 + (a - b).exp());
        let confident = p_second.max(1.0 - p_second) >= threshold;
        let w = if confident { 1.0f32 } else { 0.0 };
        if p_second > 0.5 {
            pseudo.extend([0.0, w]);
        } else {
            pseudo.extend([w, 0.0]);
        }
    }
    pseudo
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn pseudo_labels_are_the_sure_preference_and_nothing_where_it_is_unsure() {
        // σ(5) ≈ 0.993 ≥ 0.99: sure; σ(1) ≈ 0.73: not.
        let pseudo = pseudo_labels(&[0.0, 5.0, 5.0, 0.0, 0.0, 1.0, 1.0, 0.0], 0.99);
        assert_eq!(pseudo, [0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        // A lower threshold takes the unsure ones too.
        let pseudo = pseudo_labels(&[0.0, 1.0, 1.0, 0.0], 0.7);
        assert_eq!(pseudo, [0.0, 1.0, 1.0, 0.0]);
    }

    #[test]
    fn a_crop_is_one_window_per_segment_of_one_length_per_pair_within_the_bounds() {
        let (h, crop, stored) = (10, 3, 16);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let pairs = 400;
        let masks = crop_masks(pairs, h, stored, crop, &mut rng);
        let (mut lengths, mut starts_differ) = (std::collections::BTreeSet::new(), 0);
        for p in 0..pairs {
            let window = |s: usize| {
                let row = &masks[(2 * p + s) * stored..(2 * p + s + 1) * stored];
                let first = row.iter().position(|&m| m == 1.0).unwrap();
                let length = row.iter().filter(|&&m| m == 1.0).count();
                // One run of ones, nothing else.
                assert!(row[first..first + length].iter().all(|&m| m == 1.0));
                assert!(row.iter().all(|&m| m == 0.0 || m == 1.0));
                (first, length)
            };
            let ((a, la), (b, lb)) = (window(0), window(1));
            assert_eq!(la, lb, "one length per pair");
            assert!((h - crop..=h + crop).contains(&la), "{la}");
            lengths.insert(la);
            starts_differ += usize::from(a != b);
        }
        // Every length of h ± crop comes up, and the two segments' starts are drawn apart.
        assert_eq!(lengths.len(), 2 * crop + 1);
        assert!(starts_differ > pairs / 2, "{starts_differ}");
        // Where h + crop passes what is stored, lengths stop at the stored length.
        let masks = crop_masks(200, 14, 16, 4, &mut rng);
        let lengths: std::collections::BTreeSet<usize> = masks
            .chunks(16)
            .map(|row| row.iter().filter(|&&m| m == 1.0).count())
            .collect();
        assert_eq!(lengths, (10..=16).collect());
    }
}
