//! Where the simulator's moving geoms are: what a viewer draws the robot from (the browser
//! client), without a renderer of its own or the physics.

use super::*;

/// One step's poses of the moving geoms (those on a body that is not welded to the world), in
/// the order [`Poses::geom_len`] counts them; the static ones are where the model puts them.
/// Single precision: a viewer's need, and half the bytes.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("auc::Poses")]
pub struct Poses {
    /// The run.
    pub run_id: u64,
    /// Episode index.
    pub episode: u32,
    /// Control steps taken in the episode.
    pub step: u32,
    /// Simulated time in the episode (s).
    pub time: f64,
    /// Entries of `position` and `orientation` in use.
    pub geom_len: u32,
    /// Unused; zero.
    pub reserved: u32,
    /// Each geom's position in the world frame (m).
    pub position: [[f32; 3]; MAX_GEOMS],
    /// Each geom's orientation as a unit quaternion `(w, x, y, z)`.
    pub orientation: [[f32; 4]; MAX_GEOMS],
}

impl Poses {
    /// The poses of run `run_id` at `(episode, step, time)`.
    ///
    /// # Errors
    /// [`MessageError::Length`] for more geoms than a message holds, or orientations that do
    /// not match the positions in number.
    pub fn new(
        run_id: u64,
        (episode, step, time): (u32, u32, f64),
        position: &[[f32; 3]],
        orientation: &[[f32; 4]],
    ) -> Result<Self, MessageError> {
        if position.len() > MAX_GEOMS {
            return Err(MessageError::Length {
                field: "geom_len",
                got: position.len() as u64,
                expected: MAX_GEOMS as u64,
            });
        }
        if orientation.len() != position.len() {
            return Err(MessageError::Length {
                field: "orientation",
                got: orientation.len() as u64,
                expected: position.len() as u64,
            });
        }
        let mut out = Self {
            run_id,
            episode,
            step,
            time,
            geom_len: position.len() as u32,
            reserved: 0,
            position: [[0.0; 3]; MAX_GEOMS],
            orientation: [[0.0; 4]; MAX_GEOMS],
        };
        out.position[..position.len()].copy_from_slice(position);
        out.orientation[..orientation.len()].copy_from_slice(orientation);
        Ok(out)
    }

    /// The positions in use.
    pub fn positions(&self) -> &[[f32; 3]] {
        &self.position[..(self.geom_len as usize).min(MAX_GEOMS)]
    }

    /// The orientations in use.
    pub fn orientations(&self) -> &[[f32; 4]] {
        &self.orientation[..(self.geom_len as usize).min(MAX_GEOMS)]
    }

    /// Checks the run, the time, the number of geoms (`geoms`, the model's moving ones) and that
    /// every number is finite.
    ///
    /// # Errors
    /// The first [`MessageError`] found.
    pub fn validate(&self, expect: &Expect<'_>, geoms: usize) -> Result<(), MessageError> {
        same_run(self.run_id, expect)?;
        time("time", self.time, expect)?;
        length("geom_len", self.geom_len, geoms.min(MAX_GEOMS))?;
        let numbers: Vec<f64> = self
            .positions()
            .iter()
            .flatten()
            .chain(self.orientations().iter().flatten())
            .map(|&x| f64::from(x))
            .collect();
        finite("poses", &numbers)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn expect(specs: &[crate::PdpSpec]) -> Expect<'_> {
        Expect {
            run_id: 7,
            pdps: specs,
            observation_dim: 1,
            action_dim: 1,
            episode_duration: 10.0,
        }
    }

    #[test]
    fn poses_keep_what_they_were_given_and_refuse_what_does_not_fit_by_field() {
        let p = Poses::new(7, (1, 2, 0.5), &[[1.0, 2.0, 3.0]], &[[1.0, 0.0, 0.0, 0.0]]).unwrap();
        assert_eq!(p.positions(), &[[1.0, 2.0, 3.0]]);
        assert_eq!(p.orientations(), &[[1.0, 0.0, 0.0, 0.0]]);
        assert_eq!(p.validate(&expect(&[]), 1), Ok(()));
        assert!(matches!(
            p.validate(&expect(&[]), 2),
            Err(MessageError::Length {
                field: "geom_len",
                ..
            })
        ));
        let too_many = vec![[0.0; 3]; MAX_GEOMS + 1];
        let q = vec![[1.0, 0.0, 0.0, 0.0]; MAX_GEOMS + 1];
        assert!(matches!(
            Poses::new(7, (0, 0, 0.0), &too_many, &q),
            Err(MessageError::Length {
                field: "geom_len",
                ..
            })
        ));
        assert!(matches!(
            Poses::new(7, (0, 0, 0.0), &[[0.0; 3]], &[]),
            Err(MessageError::Length {
                field: "orientation",
                ..
            })
        ));
        let mut bad = p;
        bad.position[0][1] = f32::NAN;
        assert!(matches!(
            bad.validate(&expect(&[]), 1),
            Err(MessageError::NotFinite {
                field: "poses",
                index: 1,
                ..
            })
        ));
        let mut other = p;
        other.run_id = 8;
        assert!(matches!(
            other.validate(&expect(&[]), 1),
            Err(MessageError::OtherRun { .. })
        ));
    }
}
