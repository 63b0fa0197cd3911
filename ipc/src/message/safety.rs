//! The safety model's view of a state: `p_safe`, the PDPs it deems safe there, sent by the
//! controller (which owns the model) for the learner's safety term.

use super::*;

/// `p_safe` at one state the controller answered (one every `anchor_every` seconds of an
/// episode): the anchors of the learner's safety term.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Safe")]
pub struct Safe {
    /// The run.
    pub run_id: u64,
    /// Episode index.
    pub episode: u32,
    /// The state's step.
    pub step: u32,
    /// The state's time (s).
    pub time: f64,
    /// Entries of `p_safe` in use.
    pub pdp_len: u32,
    /// Bit `i` set: the model has an opinion on PDP `i` (`p_safe[i]` is it).
    pub known: u32,
    /// The safe value of each PDP.
    pub p_safe: [f64; MAX_PDPS],
}

impl Safe {
    /// `p_safe` of run `run_id` at `(episode, step, time)`, `None` where the model has no
    /// opinion.
    ///
    /// # Errors
    /// [`MessageError::Length`] for more PDPs than a message holds.
    pub fn new(
        run_id: u64,
        (episode, step, time): (u32, u32, f64),
        p_safe: &[Option<f64>],
    ) -> Result<Self, MessageError> {
        let values: Vec<f64> = p_safe.iter().map(|p| p.unwrap_or(0.0)).collect();
        let known = p_safe
            .iter()
            .enumerate()
            .filter(|(_, p)| p.is_some())
            .fold(0u32, |bits, (i, _)| bits | (1 << i));
        Ok(Self {
            run_id,
            episode,
            step,
            time,
            pdp_len: p_safe.len() as u32,
            known,
            p_safe: fill::<MAX_PDPS>("p_safe", &values)?,
        })
    }

    /// The safe value of each PDP in use, `None` where the model has no opinion.
    pub fn values(&self) -> Vec<Option<f64>> {
        (0..(self.pdp_len as usize).min(MAX_PDPS))
            .map(|i| (self.known & (1 << i) != 0).then_some(self.p_safe[i]))
            .collect()
    }

    /// Checks the run, the width, the time and that every value given is finite.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        let n = length("pdp_len", self.pdp_len, expect.pdps.len())?;
        time("time", self.time, expect)?;
        let known: Vec<f64> = self.values().into_iter().flatten().collect();
        finite("p_safe", &known)?;
        if self.known >> n != 0 {
            return Err(MessageError::Length {
                field: "known",
                got: u64::from(u32::BITS - self.known.leading_zeros()),
                expected: n as u64,
            });
        }
        Ok(())
    }
}
