//! What a viewer needs to draw a plant without MuJoCo or a renderer of its own: the visible
//! geoms' shapes and colours once ([`Scene`]), then the moving ones' poses every step
//! ([`Moving::poses`], sent as [`auc_ipc::message::Poses`]). The browser client draws from these.

use mujoco_rs::prelude::MjModel;

use crate::physics::Physics;

/// Geoms and sites of these groups are drawn (MuJoCo's viewer shows groups 0–2 by default).
const VISIBLE_GROUPS: std::ops::Range<i32> = 0..3;

/// A shape: MuJoCo's geom types a viewer draws (a mesh or height field is drawn as its bounding
/// box).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// An infinite plane (drawn `size[0]` × `size[1]` half-extents, or large where zero).
    Plane,
    /// Radius `size[0]`.
    Sphere,
    /// Radius `size[0]`, half-length `size[1]` along z.
    Capsule,
    /// Semi-axes `size`.
    Ellipsoid,
    /// Radius `size[0]`, half-height `size[1]` along z.
    Cylinder,
    /// Half-extents `size`.
    Box,
}

/// One thing to draw.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Part {
    /// The geom's or site's name in the model (empty where it has none).
    pub name: String,
    /// Its shape.
    pub shape: Shape,
    /// MuJoCo's size parameters for the shape.
    pub size: [f64; 3],
    /// Colour and opacity, 0–1.
    pub rgba: [f32; 4],
    /// Its index in each [`auc_ipc::message::Poses`] for a moving geom; `None` for a static one.
    pub moving: Option<usize>,
    /// Where a static part is (world frame, m); a moving one's first pose.
    pub position: [f64; 3],
    /// Its orientation, a unit quaternion `(w, x, y, z)`.
    pub orientation: [f64; 4],
}

/// A plant as a viewer sees it.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Scene {
    /// The domain.
    pub domain: String,
    /// What to draw.
    pub parts: Vec<Part>,
    /// Where the camera looks: `Some(i)`, follow moving geom `i` (one body moving as a whole: a
    /// DMC robot); `None`, a fixed view of the whole (the swarm's arena).
    pub follow: Option<usize>,
    /// The model's extent (m): the camera's distance scales with it.
    pub extent: f64,
}

/// The model's moving geoms: those a viewer draws that lie on a body not welded to the world,
/// in model order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Moving {
    geoms: Vec<usize>,
}

fn visible(group: i32, rgba: [f32; 4]) -> bool {
    VISIBLE_GROUPS.contains(&group) && rgba[3] > 0.0
}

/// The colour drawn: material `material`'s where there is one (-1: none), else `own`.
fn rgba(model: &MjModel, material: i32, own: [f32; 4]) -> [f32; 4] {
    usize::try_from(material).map_or(own, |m| model.mat_rgba()[m])
}

fn geom_rgba(model: &MjModel, g: usize) -> [f32; 4] {
    rgba(model, model.geom_matid()[g], model.geom_rgba()[g])
}

fn site_rgba(model: &MjModel, s: usize) -> [f32; 4] {
    rgba(model, model.site_matid()[s], model.site_rgba()[s])
}

/// MuJoCo's geom type code as a [`Shape`], with a mesh's or height field's bounding box
/// (`aabb` half-sizes) as its size; `None` for types no viewer draws here.
fn shape(code: i32, size: [f64; 3], aabb: [f64; 6]) -> Option<(Shape, [f64; 3])> {
    Some(match code {
        0 => (Shape::Plane, size),
        2 => (Shape::Sphere, size),
        3 => (Shape::Capsule, size),
        4 => (Shape::Ellipsoid, size),
        5 => (Shape::Cylinder, size),
        6 => (Shape::Box, size),
        1 | 7 | 8 => (Shape::Box, [aabb[3], aabb[4], aabb[5]]),
        _ => return None,
    })
}

impl Moving {
    /// The moving geoms of `model`.
    pub fn of(model: &MjModel) -> Self {
        let weld = model.body_weldid();
        let geoms = (0..model.geom_bodyid().len())
            .filter(|&g| {
                let body = model.geom_bodyid()[g] as usize;
                weld[body] != 0
                    && visible(model.geom_group()[g], geom_rgba(model, g))
                    && shape(model.geom_type()[g] as i32, [0.0; 3], [0.0; 6]).is_some()
            })
            .collect();
        Self { geoms }
    }

    /// How many there are.
    pub fn len(&self) -> usize {
        self.geoms.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.geoms.is_empty()
    }

    /// Their positions and orientations now (from the last forward kinematics).
    pub fn poses(&self, physics: &Physics) -> (Vec<[f32; 3]>, Vec<[f32; 4]>) {
        let data = physics.data();
        let (xpos, xmat) = (data.geom_xpos(), data.geom_xmat());
        self.geoms
            .iter()
            .map(|&g| {
                let p = xpos[g].map(|x| x as f32);
                let q = quaternion(&xmat[g]).map(|x| x as f32);
                (p, q)
            })
            .unzip()
    }
}

/// The unit quaternion `(w, x, y, z)` of a row-major rotation matrix (Shepperd's method, as
/// MuJoCo's `mju_mat2Quat`).
pub fn quaternion(m: &[f64; 9]) -> [f64; 4] {
    let trace = m[0] + m[4] + m[8];
    let q = if trace > 0.0 {
        let s = 2.0 * (1.0 + trace).sqrt();
        [
            0.25 * s,
            (m[7] - m[5]) / s,
            (m[2] - m[6]) / s,
            (m[3] - m[1]) / s,
        ]
    } else if m[0] > m[4] && m[0] > m[8] {
        let s = 2.0 * (1.0 + m[0] - m[4] - m[8]).sqrt();
        [
            (m[7] - m[5]) / s,
            0.25 * s,
            (m[1] + m[3]) / s,
            (m[2] + m[6]) / s,
        ]
    } else if m[4] > m[8] {
        let s = 2.0 * (1.0 + m[4] - m[0] - m[8]).sqrt();
        [
            (m[2] - m[6]) / s,
            (m[1] + m[3]) / s,
            0.25 * s,
            (m[5] + m[7]) / s,
        ]
    } else {
        let s = 2.0 * (1.0 + m[8] - m[0] - m[4]).sqrt();
        [
            (m[3] - m[1]) / s,
            (m[2] + m[6]) / s,
            (m[5] + m[7]) / s,
            0.25 * s,
        ]
    };
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    let q = q.map(|x| x / n);
    // One sign for one rotation: w ≥ 0.
    if q[0] < 0.0 { q.map(|x| -x) } else { q }
}

impl Scene {
    /// The scene of `physics` (domain `domain`) as it stands now.
    pub fn of(domain: &str, physics: &Physics) -> Self {
        let model = physics.model();
        let data = physics.data();
        let moving = Moving::of(model);
        let weld = model.body_weldid();
        let root = model.body_rootid();
        let mut parts = Vec::new();
        let name = |kind, id| {
            model
                .id_to_name(kind, id)
                .map_or_else(String::new, str::to_string)
        };
        for g in 0..model.geom_bodyid().len() {
            let rgba = geom_rgba(model, g);
            let Some((shape, size)) = shape(
                model.geom_type()[g] as i32,
                model.geom_size()[g],
                model.geom_aabb()[g],
            ) else {
                continue;
            };
            if !visible(model.geom_group()[g], rgba) {
                continue;
            }
            let slot = moving.geoms.iter().position(|&m| m == g);
            let body = model.geom_bodyid()[g] as usize;
            if slot.is_none() && weld[body] != 0 {
                continue;
            }
            parts.push(Part {
                name: name(mujoco_rs::prelude::MjtObjBase::mjOBJ_GEOM, g),
                shape,
                size,
                rgba,
                moving: slot,
                position: data.geom_xpos()[g],
                orientation: quaternion(&data.geom_xmat()[g]),
            });
        }
        for s in 0..model.site_bodyid().len() {
            let rgba = site_rgba(model, s);
            let body = model.site_bodyid()[s] as usize;
            // Sites on moving bodies mark sensors, not things a person looks at.
            if weld[body] != 0 || !visible(model.site_group()[s], rgba) {
                continue;
            }
            let Some((shape, size)) =
                shape(model.site_type()[s] as i32, model.site_size()[s], [0.0; 6])
            else {
                continue;
            };
            parts.push(Part {
                name: name(mujoco_rs::prelude::MjtObjBase::mjOBJ_SITE, s),
                shape,
                size,
                rgba,
                moving: None,
                position: data.site_xpos()[s],
                orientation: quaternion(&data.site_xmat()[s]),
            });
        }
        let roots: std::collections::BTreeSet<i32> = moving
            .geoms
            .iter()
            .map(|&g| root[model.geom_bodyid()[g] as usize])
            .collect();
        Self {
            domain: domain.into(),
            parts,
            follow: (roots.len() == 1).then_some(0),
            extent: model.stat().extent,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quaternion_of_a_rotation_matrix_turns_as_the_matrix_does() {
        // 90° about z: x → y.
        let m = [0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0];
        let q = quaternion(&m);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        for (a, b) in q.iter().zip([h, 0.0, 0.0, h]) {
            assert!((a - b).abs() < 1e-12, "{q:?}");
        }
        // 180° about x: the w = 0 branch.
        let m = [1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0];
        let q = quaternion(&m);
        assert!(
            (q[1].abs() - 1.0).abs() < 1e-12 && q[0].abs() < 1e-12,
            "{q:?}"
        );
        assert_eq!(
            quaternion(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]),
            [1.0, 0.0, 0.0, 0.0]
        );
    }
}
