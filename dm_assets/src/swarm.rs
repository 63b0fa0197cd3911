//! The drone-swarm MJCF, generated from a layout.
//!
//! Each drone is a body with four joints — planar slides `x` and `y`, an altitude slide `z` and a
//! `yaw` hinge — and a sphere geom. The planar slides are driven by velocity actuators (the
//! plant's commanded velocities); altitude and yaw are held at their set-points by position
//! servos, with gravity compensated on the body (`gravcomp`). Obstacles are static vertical
//! cylinders; the goal is a site. Drones collide with each other and with obstacles, not with
//! the floor.

use std::fmt::Write as _;

use auc_ipc::{SettingError, setting};
use serde::{Deserialize, Serialize};

use crate::AssetError;

/// A static vertical cylinder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Centre, x (m).
    pub x: f64,
    /// Centre, y (m).
    pub y: f64,
    /// Radius (m).
    pub radius: f64,
}

/// Everything the drone-swarm model is built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwarmLayout {
    /// Number of drones.
    pub n_drones: usize,
    /// Collision radius of a drone (m).
    pub drone_radius: f64,
    /// Mass of a drone (kg).
    pub drone_mass: f64,
    /// Flight altitude held by the altitude servo (m).
    pub altitude: f64,
    /// Centre of the start grid (x, y).
    pub start: [f64; 2],
    /// Spacing of the start grid (m).
    pub start_spacing: f64,
    /// Goal position (x, y).
    pub goal: [f64; 2],
    /// A drone within this distance of the goal has arrived (m).
    pub goal_radius: f64,
    /// The obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Height of the obstacle cylinders (m).
    pub obstacle_height: f64,
    /// Half the side of the square floor (m).
    pub arena_half_size: f64,
    /// Physics time step (s).
    pub timestep: f64,
    /// Velocity-actuator gain `kv` (N·s/m): force = kv·(commanded − actual velocity).
    pub velocity_gain: f64,
    /// Largest commanded planar speed per axis (m/s), the velocity actuators' control range.
    pub max_speed: f64,
}

impl Default for SwarmLayout {
    fn default() -> Self {
        Self {
            n_drones: 12,
            drone_radius: 0.15,
            drone_mass: 0.5,
            altitude: 1.0,
            start: [-8.0, 0.0],
            start_spacing: 0.8,
            goal: [8.0, 0.0],
            goal_radius: 1.5,
            obstacles: vec![
                Obstacle {
                    x: -3.5,
                    y: 0.9,
                    radius: 0.6,
                },
                Obstacle {
                    x: -1.0,
                    y: -0.8,
                    radius: 0.7,
                },
                Obstacle {
                    x: 1.5,
                    y: 1.4,
                    radius: 0.5,
                },
                Obstacle {
                    x: 3.5,
                    y: -0.3,
                    radius: 0.6,
                },
                Obstacle {
                    x: 0.2,
                    y: 3.0,
                    radius: 0.5,
                },
            ],
            obstacle_height: 2.5,
            arena_half_size: 12.0,
            timestep: 0.01,
            velocity_gain: 10.0,
            max_speed: 2.0,
        }
    }
}

impl SwarmLayout {
    /// Checks that the layout can be built and simulated.
    ///
    /// # Errors
    /// The first setting that cannot be used, its key relative to the layout.
    pub fn validate(&self) -> Result<(), SettingError> {
        let positive = [
            ("drone_radius", self.drone_radius),
            ("drone_mass", self.drone_mass),
            ("altitude", self.altitude),
            ("start_spacing", self.start_spacing),
            ("goal_radius", self.goal_radius),
            ("obstacle_height", self.obstacle_height),
            ("arena_half_size", self.arena_half_size),
            ("timestep", self.timestep),
            ("velocity_gain", self.velocity_gain),
            ("max_speed", self.max_speed),
        ];
        for (name, value) in positive {
            setting::positive(name, value)?;
        }
        setting::at_least("n_drones", self.n_drones, 1)?;
        for (name, point) in [("start", self.start), ("goal", self.goal)] {
            for (i, c) in point.iter().enumerate() {
                setting::finite(&format!("{name}[{i}]"), *c)?;
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            setting::finite(&format!("obstacles[{i}].x"), o.x)?;
            setting::finite(&format!("obstacles[{i}].y"), o.y)?;
            setting::positive(&format!("obstacles[{i}].radius"), o.radius)?;
        }
        Ok(())
    }

    /// The start-grid position of drone `i` (x, y): a near-square grid centred on `start`.
    pub fn start_position(&self, i: usize) -> [f64; 2] {
        let cols = (self.n_drones as f64).sqrt().ceil() as usize;
        let rows = self.n_drones.div_ceil(cols);
        let (row, col) = (i / cols, i % cols);
        let offset = |k: usize, n: usize| (k as f64 - (n as f64 - 1.0) / 2.0) * self.start_spacing;
        [
            self.start[0] + offset(row, rows),
            self.start[1] + offset(col, cols),
        ]
    }

    /// The MJCF text of the swarm.
    ///
    /// # Errors
    /// [`AssetError::Layout`] when [`Self::validate`] refuses the layout.
    pub fn mjcf(&self) -> Result<String, AssetError> {
        self.validate()
            .map_err(|e| AssetError::Layout(e.to_string()))?;
        let mut xml = String::new();
        // Writing into a String cannot fail.
        let _ = self.write_mjcf(&mut xml);
        Ok(xml)
    }

    fn write_mjcf(&self, x: &mut String) -> std::fmt::Result {
        let r = self.drone_radius;
        let v = self.max_speed;
        writeln!(x, r#"<mujoco model="drone_swarm">"#)?;
        writeln!(
            x,
            r#"  <option timestep="{}" integrator="implicitfast"/>"#,
            self.timestep
        )?;
        writeln!(x, r#"  <default>"#)?;
        writeln!(x, r#"    <joint damping="0" armature="0.001"/>"#)?;
        writeln!(
            x,
            r#"    <geom contype="1" conaffinity="1" condim="3" friction="0.3 0.005 0.0001"/>"#
        )?;
        writeln!(x, r#"  </default>"#)?;
        writeln!(x, r#"  <worldbody>"#)?;
        writeln!(
            x,
            r#"    <light pos="0 0 20" dir="0 0 -1" directional="true"/>"#
        )?;
        let a = self.arena_half_size;
        writeln!(
            x,
            r#"    <geom name="floor" type="plane" size="{a} {a} 0.1" contype="0" conaffinity="0" rgba=".2 .3 .4 1"/>"#
        )?;
        writeln!(
            x,
            r#"    <site name="goal" type="cylinder" pos="{} {} 0.01" size="{} 0.01" rgba="0 .8 0 .3"/>"#,
            self.goal[0], self.goal[1], self.goal_radius
        )?;
        let h = self.obstacle_height / 2.0;
        for (i, o) in self.obstacles.iter().enumerate() {
            writeln!(
                x,
                r#"    <geom name="obstacle_{i}" type="cylinder" pos="{} {} {h}" size="{} {h}" rgba=".7 .3 .3 1"/>"#,
                o.x, o.y, o.radius
            )?;
        }
        for i in 0..self.n_drones {
            let [px, py] = self.start_position(i);
            writeln!(
                x,
                r#"    <body name="drone_{i}" pos="{px} {py} {}" gravcomp="1">"#,
                self.altitude
            )?;
            for (axis, kind, dir) in [
                ("x", "slide", "1 0 0"),
                ("y", "slide", "0 1 0"),
                ("z", "slide", "0 0 1"),
                ("yaw", "hinge", "0 0 1"),
            ] {
                writeln!(
                    x,
                    r#"      <joint name="drone_{i}_{axis}" type="{kind}" axis="{dir}"/>"#
                )?;
            }
            writeln!(
                x,
                r#"      <geom name="drone_{i}" type="sphere" size="{r}" mass="{}" rgba=".9 .6 .1 1"/>"#,
                self.drone_mass
            )?;
            writeln!(x, r#"    </body>"#)?;
        }
        writeln!(x, r#"  </worldbody>"#)?;
        writeln!(x, r#"  <actuator>"#)?;
        let kv = self.velocity_gain;
        for i in 0..self.n_drones {
            for axis in ["x", "y"] {
                writeln!(
                    x,
                    r#"    <velocity name="drone_{i}_v{axis}" joint="drone_{i}_{axis}" kv="{kv}" ctrlrange="{} {v}"/>"#,
                    -v
                )?;
            }
            writeln!(
                x,
                r#"    <position name="drone_{i}_altitude" joint="drone_{i}_z" kp="60" kv="8" ctrlrange="-1 1"/>"#
            )?;
            writeln!(
                x,
                r#"    <position name="drone_{i}_yaw" joint="drone_{i}_yaw" kp="1" kv="0.1" ctrlrange="-3.15 3.15"/>"#
            )?;
        }
        writeln!(x, r#"  </actuator>"#)?;
        writeln!(x, r#"</mujoco>"#)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_layout_is_valid_and_its_mjcf_is_xml_with_every_drone_and_obstacle() {
        let sut = SwarmLayout::default();
        let xml = sut.mjcf().unwrap();
        let doc = roxmltree::Document::parse(&xml).unwrap();
        let named = |tag: &str, prefix: &str| {
            doc.descendants()
                .filter(|n| n.has_tag_name(tag))
                .filter(|n| {
                    n.attribute("name")
                        .is_some_and(|name| name.starts_with(prefix))
                })
                .count()
        };
        assert_eq!(named("body", "drone_"), sut.n_drones);
        assert_eq!(named("geom", "obstacle_"), sut.obstacles.len());
        assert_eq!(named("velocity", "drone_"), 2 * sut.n_drones);
        assert_eq!(named("position", "drone_"), 2 * sut.n_drones);
        assert_eq!(named("site", "goal"), 1);
    }

    #[test]
    fn start_positions_are_distinct_and_centred_on_the_start() {
        let sut = SwarmLayout::default();
        let positions: Vec<_> = (0..sut.n_drones).map(|i| sut.start_position(i)).collect();
        for (i, a) in positions.iter().enumerate() {
            for b in &positions[i + 1..] {
                let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
                assert!(d >= sut.start_spacing - 1e-12);
            }
        }
        let mean_x = positions.iter().map(|p| p[0]).sum::<f64>() / positions.len() as f64;
        assert!((mean_x - sut.start[0]).abs() < 1e-9);
    }

    #[test]
    fn a_layout_with_a_negative_radius_is_refused_by_field() {
        let sut = SwarmLayout {
            drone_radius: -1.0,
            ..SwarmLayout::default()
        };
        let message = sut.mjcf().unwrap_err().to_string();
        assert!(message.contains("drone_radius"), "{message}");
    }

    #[test]
    fn a_layout_reads_from_toml_with_defaults_and_refuses_unknown_fields() {
        let sut: SwarmLayout = toml::from_str("n_drones = 3").unwrap();
        assert_eq!(sut.n_drones, 3);
        assert_eq!(sut.goal, SwarmLayout::default().goal);
        assert!(toml::from_str::<SwarmLayout>("n_drone = 3").is_err());
    }
}
