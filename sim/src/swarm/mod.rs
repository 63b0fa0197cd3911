//! The drone-swarm domain: the potential-field plant of thesis eq. 3.2–3.4 driving MuJoCo.
//!
//! Each drone's commanded planar velocity is the sum of four behaviours (eq. 3.2), each a
//! potential field shaped by one plant dynamic parameter (PDP):
//!
//! * **GAF**, goal attraction: `k_goal · (goal − p)`, its norm capped at `goal_speed`.
//! * **ORF**, obstacle repulsion, within the *repulsive obstacle threshold* `T_OR`: for every
//!   obstacle whose surface is closer than `T_OR` (clearance `d`), a push along the outward
//!   normal of magnitude `k_obs · (exp(−d/ℓ_o) − exp(−T_OR/ℓ_o))` — the `exp(−‖σ‖)` field of
//!   eq. 3.3, shifted to vanish at the threshold so it switches on continuously.
//! * **CAF**, centroid attraction, beyond the *attractive centroid threshold* `T_CA`: with `c`
//!   the vector from the drone to its local cluster's centroid, `k_ca · (‖c‖ − T_CA) · ĉ` when
//!   `‖c‖ > T_CA`.
//! * **CRF**, centroid repulsion, within the *repulsive centroid threshold* `T_CR`: for every
//!   other member of the drone's local cluster closer than `T_CR` (centre distance `d`), a push
//!   away from it of magnitude `k_cr · (exp(−d/ℓ_c) − exp(−T_CR/ℓ_c))`.
//!
//!   The thesis writes CRF as a repulsion from the subcluster's centre, "so that none of the
//!   drones collide with each other". A repulsion from the centroid alone cannot do that: two
//!   drones can be close to each other and far from their common centroid (measured here: with
//!   a centroid-only CRF, default PDPs gave 400–800 colliding drone-pair steps per episode at
//!   every gain tried). Repelling from each close member of the local cluster — the centre of
//!   each close pair — keeps the thesis's threshold semantics and does what the behaviour is for.
//!
//! A drone's *local cluster*, whose centroid the centroid fields use, is the drone and its
//! nearest neighbours, *local cluster size* drones in all (the PDP is rounded to an integer in
//! `[1, N]`; "the number of neighbours in a local cluster, for determining the centroid"). The sum is
//! capped at the actuators' speed and sent to each drone's two velocity actuators; altitude and
//! yaw are held by servos (see [`auc_dm_assets::swarm`]).
//!
//! The environment's action *is* the PDP vector. Reward: the decrease of the swarm's mean
//! distance to the goal over the step, minus `collision_penalty` per colliding pair. The episode
//! ends when every drone is within the goal radius, or after `episode_steps` control steps.

use auc_dm_assets::SwarmLayout;
use auc_ipc::{SettingError, setting};
use mujoco_rs::prelude::MjtObjBase;
use serde::{Deserialize, Serialize};

use crate::env::{EnvSpec, Episode, ModelSizes, PdpSpec, SafetyMetrics, Step, check_action};
use crate::numpy::RandomState;
use crate::physics::Physics;
use crate::{Env, SimError};

/// The domain's name.
pub const DOMAIN: &str = pdp::NAME;

/// Indices of the PDPs in the action and PDP vectors (the drone-swarm domain's).
pub use auc_domains::drone_swarm as pdp;

/// Gains and length scales of the potential fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FieldGains {
    /// Goal attraction gain (1/s).
    pub goal: f64,
    /// Cap on the goal-attraction speed (m/s).
    pub goal_speed: f64,
    /// Obstacle repulsion gain (m/s).
    pub obstacle: f64,
    /// Obstacle repulsion length scale `ℓ_o` (m).
    pub obstacle_length: f64,
    /// Centroid attraction gain (1/s).
    pub centroid_attraction: f64,
    /// Centroid repulsion gain (m/s).
    pub centroid_repulsion: f64,
    /// Centroid repulsion length scale `ℓ_c` (m).
    pub centroid_length: f64,
}

impl Default for FieldGains {
    fn default() -> Self {
        Self {
            goal: 0.5,
            goal_speed: 1.2,
            obstacle: 4.0,
            obstacle_length: 0.5,
            centroid_attraction: 0.8,
            centroid_repulsion: 4.0,
            centroid_length: 0.5,
        }
    }
}

/// The drone-swarm environment's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SwarmConfig {
    /// The model: drones, obstacles, goal, actuators.
    pub layout: SwarmLayout,
    /// The potential fields.
    pub gains: FieldGains,
    /// Physics steps per control step.
    pub n_sub_steps: usize,
    /// Control steps per episode.
    pub episode_steps: usize,
    /// Reward subtracted per colliding pair and step.
    pub collision_penalty: f64,
    /// Half-width of the uniform jitter added to start positions at reset (m).
    pub start_jitter: f64,
}

impl Default for SwarmConfig {
    fn default() -> Self {
        Self {
            layout: SwarmLayout::default(),
            gains: FieldGains::default(),
            n_sub_steps: 5,
            episode_steps: 600,
            collision_penalty: 1.0,
            start_jitter: 0.15,
        }
    }
}

impl FieldGains {
    /// Checks every gain and length (keys relative to `[swarm.gains]`).
    ///
    /// # Errors
    /// The first that cannot be used: every one must be a positive finite number.
    pub fn validate(&self) -> Result<(), SettingError> {
        for (key, value) in [
            ("goal", self.goal),
            ("goal_speed", self.goal_speed),
            ("obstacle", self.obstacle),
            ("obstacle_length", self.obstacle_length),
            ("centroid_attraction", self.centroid_attraction),
            ("centroid_repulsion", self.centroid_repulsion),
            ("centroid_length", self.centroid_length),
        ] {
            setting::positive(key, value)?;
        }
        Ok(())
    }
}

impl SwarmConfig {
    /// Checks the whole section (keys relative to `[swarm]`).
    ///
    /// # Errors
    /// The first setting that cannot be used.
    pub fn validate(&self) -> Result<(), SettingError> {
        self.layout.validate().map_err(|e| e.within("layout"))?;
        self.gains.validate().map_err(|e| e.within("gains"))?;
        setting::at_least("n_sub_steps", self.n_sub_steps, 1)?;
        setting::at_least("episode_steps", self.episode_steps, 1)?;
        setting::non_negative("collision_penalty", self.collision_penalty)?;
        setting::non_negative("start_jitter", self.start_jitter)?;
        Ok(())
    }
}

/// The PDP specs of a swarm of `n` drones.
pub fn pdp_specs(n_drones: usize) -> Vec<PdpSpec> {
    pdp::specs(n_drones)
}

/// The PDPs the plant runs with, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwarmPdps {
    /// `T_CA` (m).
    pub attractive_centroid: f64,
    /// `T_CR` (m).
    pub repulsive_centroid: f64,
    /// `T_OR` (m).
    pub repulsive_obstacle: f64,
    /// Drones per local cluster.
    pub cluster_size: usize,
}

impl SwarmPdps {
    /// Validates a PDP vector against `specs`.
    ///
    /// # Errors
    /// [`SimError::LengthMismatch`], [`SimError::NotFinite`] or [`SimError::PdpOutOfRange`].
    pub fn from_vector(values: &[f64], specs: &[PdpSpec]) -> Result<Self, SimError> {
        if values.len() != specs.len() {
            return Err(SimError::LengthMismatch {
                what: "drone-swarm PDP vector".into(),
                expected: specs.len(),
                got: values.len(),
            });
        }
        crate::physics::check_finite("PDP vector", values)?;
        for (value, spec) in values.iter().zip(specs) {
            if *value < spec.low || *value > spec.high {
                return Err(SimError::PdpOutOfRange {
                    name: spec.name.clone(),
                    value: *value,
                    low: spec.low,
                    high: spec.high,
                });
            }
        }
        Ok(Self {
            attractive_centroid: values[pdp::ATTRACTIVE_CENTROID],
            repulsive_centroid: values[pdp::REPULSIVE_CENTROID],
            repulsive_obstacle: values[pdp::REPULSIVE_OBSTACLE],
            cluster_size: values[pdp::CLUSTER_SIZE].round() as usize,
        })
    }

    /// The vector form, cluster size as the integer applied.
    pub fn to_vector(self) -> Vec<f64> {
        vec![
            self.attractive_centroid,
            self.repulsive_centroid,
            self.repulsive_obstacle,
            self.cluster_size as f64,
        ]
    }
}

/// The four behaviours' contributions to one drone's velocity (m/s), before capping.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Behaviours {
    /// Goal attraction.
    pub goal: [f64; 2],
    /// Obstacle repulsion.
    pub obstacle: [f64; 2],
    /// Centroid attraction.
    pub centroid_attraction: [f64; 2],
    /// Centroid repulsion.
    pub centroid_repulsion: [f64; 2],
}

impl Behaviours {
    /// Their sum, eq. 3.2.
    pub fn total(&self) -> [f64; 2] {
        let parts = [
            self.goal,
            self.obstacle,
            self.centroid_attraction,
            self.centroid_repulsion,
        ];
        parts
            .iter()
            .fold([0.0, 0.0], |acc, v| [acc[0] + v[0], acc[1] + v[1]])
    }
}

/// The potential-field plant: positions and PDPs in, commanded velocities out.
#[derive(Debug, Clone)]
pub struct Plant<'a> {
    /// The layout (goal, obstacles, radii, speed cap).
    pub layout: &'a SwarmLayout,
    /// The field gains.
    pub gains: &'a FieldGains,
}

impl Plant<'_> {
    /// The local cluster of drone `i`: the drone itself and its `cluster_size − 1` nearest
    /// neighbours (ties broken by index), as indices in ascending order.
    pub fn local_cluster(
        &self,
        positions: &[[f64; 2]],
        i: usize,
        cluster_size: usize,
    ) -> Vec<usize> {
        let mut scratch = Scratch::default();
        self.fill_local_cluster(positions, i, cluster_size, &mut scratch);
        scratch.members
    }

    fn fill_local_cluster(
        &self,
        positions: &[[f64; 2]],
        i: usize,
        cluster_size: usize,
        scratch: &mut Scratch,
    ) {
        let k = cluster_size.clamp(1, positions.len().max(1));
        let others = &mut scratch.neighbours;
        others.clear();
        others.extend(
            (0..positions.len())
                .filter(|&j| j != i)
                .map(|j| (norm_squared(sub(positions[j], positions[i])), j)),
        );
        if k > 1 && k - 1 < others.len() {
            // The k − 1 nearest, in no particular order; ties go to the lower index.
            others.select_nth_unstable_by(k - 2, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        }
        others.truncate(k - 1);
        let members = &mut scratch.members;
        members.clear();
        members.push(i);
        members.extend(others.iter().map(|&(_, j)| j));
        members.sort_unstable();
    }

    /// The behaviours acting on drone `i`.
    pub fn behaviours(&self, positions: &[[f64; 2]], i: usize, pdps: &SwarmPdps) -> Behaviours {
        self.behaviours_with(positions, i, pdps, &mut Scratch::default())
    }

    fn behaviours_with(
        &self,
        positions: &[[f64; 2]],
        i: usize,
        pdps: &SwarmPdps,
        scratch: &mut Scratch,
    ) -> Behaviours {
        let g = self.gains;
        let p = positions[i];
        let mut out = Behaviours::default();

        let to_goal = sub(self.layout.goal, p);
        let goal = scale(to_goal, g.goal);
        out.goal = cap(goal, g.goal_speed);

        let threshold = pdps.repulsive_obstacle;
        for o in &self.layout.obstacles {
            let away = sub(p, [o.x, o.y]);
            let distance = norm(away);
            let clearance = distance - o.radius - self.layout.drone_radius;
            if clearance < threshold && distance > 0.0 {
                let magnitude = g.obstacle * vanishing_at(threshold, clearance, g.obstacle_length);
                out.obstacle = add(out.obstacle, scale(away, magnitude / distance));
            }
        }

        self.fill_local_cluster(positions, i, pdps.cluster_size, scratch);
        let members = &scratch.members;
        let n = members.len() as f64;
        let centroid = members
            .iter()
            .fold([0.0, 0.0], |acc, &j| add(acc, scale(positions[j], 1.0 / n)));
        let to_centroid = sub(centroid, p);
        let r = norm(to_centroid);
        if r > pdps.attractive_centroid {
            out.centroid_attraction = scale(
                to_centroid,
                g.centroid_attraction * (r - pdps.attractive_centroid) / r,
            );
        }
        for &j in members.iter().filter(|&&j| j != i) {
            let away = sub(p, positions[j]);
            let d = norm(away);
            if d < pdps.repulsive_centroid && d > 1e-12 {
                let magnitude = g.centroid_repulsion
                    * vanishing_at(pdps.repulsive_centroid, d, g.centroid_length);
                out.centroid_repulsion = add(out.centroid_repulsion, scale(away, magnitude / d));
            }
        }
        out
    }

    /// Every drone's commanded velocity: the behaviours' sum, its norm capped at the
    /// actuators' speed.
    pub fn commanded_velocities(&self, positions: &[[f64; 2]], pdps: &SwarmPdps) -> Vec<[f64; 2]> {
        let mut scratch = Scratch::default();
        self.commanded_velocities_with(positions, pdps, &mut scratch);
        scratch.velocities
    }

    /// [`Self::commanded_velocities`] into `scratch.velocities`, allocating nothing once the
    /// buffers have grown.
    fn commanded_velocities_with(
        &self,
        positions: &[[f64; 2]],
        pdps: &SwarmPdps,
        scratch: &mut Scratch,
    ) {
        let mut velocities = std::mem::take(&mut scratch.velocities);
        velocities.clear();
        for i in 0..positions.len() {
            let total = self.behaviours_with(positions, i, pdps, scratch).total();
            velocities.push(cap(total, self.layout.max_speed));
        }
        scratch.velocities = velocities;
    }

    /// The swarm's geometry in the units of its PDPs — what each threshold sets, measured: the
    /// mean distance of a drone to its local centroid (`T_CA`), the mean distance of a drone to
    /// the nearest other member of its local cluster (`T_CR`; the nearest drone when clusters
    /// are single drones), the smallest drone–obstacle clearance (`T_OR`; infinite without
    /// obstacles), and the cluster size run with.
    pub fn geometry(&self, positions: &[[f64; 2]], pdps: &SwarmPdps) -> [f64; 4] {
        let mut scratch = Scratch::default();
        let n = positions.len();
        let (mut to_centroid, mut spacing) = (0.0, 0.0);
        for (i, &p) in positions.iter().enumerate() {
            self.fill_local_cluster(positions, i, pdps.cluster_size.max(2), &mut scratch);
            let members = &scratch.members;
            let nearest = members
                .iter()
                .filter(|&&j| j != i)
                .map(|&j| norm(sub(positions[j], p)))
                .fold(f64::INFINITY, f64::min);
            spacing += if nearest.is_finite() { nearest } else { 0.0 };
            self.fill_local_cluster(positions, i, pdps.cluster_size, &mut scratch);
            let members = &scratch.members;
            let k = members.len() as f64;
            let centroid = members
                .iter()
                .fold([0.0, 0.0], |acc, &j| add(acc, scale(positions[j], 1.0 / k)));
            to_centroid += norm(sub(centroid, p));
        }
        let clearance = positions
            .iter()
            .flat_map(|&p| {
                self.layout
                    .obstacles
                    .iter()
                    .map(move |o| norm(sub(p, [o.x, o.y])) - o.radius - self.layout.drone_radius)
            })
            .fold(f64::INFINITY, f64::min);
        let n = n.max(1) as f64;
        [
            to_centroid / n,
            spacing / n,
            clearance,
            pdps.cluster_size as f64,
        ]
    }

    /// Safety metrics of a configuration.
    pub fn safety(&self, positions: &[[f64; 2]]) -> SafetyMetrics {
        let r = self.layout.drone_radius;
        let mut metrics = SafetyMetrics::NOT_APPLICABLE;
        for (i, a) in positions.iter().enumerate() {
            for b in &positions[i + 1..] {
                let clearance = norm(sub(*a, *b)) - 2.0 * r;
                metrics.min_agent_distance = metrics.min_agent_distance.min(clearance);
                metrics.collisions += u32::from(clearance < 0.0);
            }
            for o in &self.layout.obstacles {
                let clearance = norm(sub(*a, [o.x, o.y])) - o.radius - r;
                metrics.min_obstacle_distance = metrics.min_obstacle_distance.min(clearance);
                metrics.collisions += u32::from(clearance < 0.0);
            }
        }
        metrics
    }
}

/// The repulsive fields' profile: `exp(−d/ℓ) − exp(−T/ℓ)`, the thesis's `exp(−‖·‖)` shifted to
/// vanish at the threshold `T`, so a field switches on continuously as a drone crosses it.
fn vanishing_at(threshold: f64, distance: f64, length: f64) -> f64 {
    (-distance / length).exp() - (-threshold / length).exp()
}

fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

fn scale(a: [f64; 2], s: f64) -> [f64; 2] {
    [a[0] * s, a[1] * s]
}

fn norm_squared(a: [f64; 2]) -> f64 {
    a[0] * a[0] + a[1] * a[1]
}

/// Euclidean norm; positions are metres in a bounded arena, so no overflow guard (`hypot`) is
/// needed, and `sqrt` is several times cheaper.
fn norm(a: [f64; 2]) -> f64 {
    norm_squared(a).sqrt()
}

fn cap(v: [f64; 2], max: f64) -> [f64; 2] {
    let n = norm(v);
    if n > max { scale(v, max / n) } else { v }
}

/// Buffers the plant reuses from step to step.
#[derive(Debug, Clone, Default)]
struct Scratch {
    neighbours: Vec<(f64, usize)>,
    members: Vec<usize>,
    velocities: Vec<[f64; 2]>,
}

/// Addresses of one drone in the MuJoCo model.
#[derive(Debug, Clone, Copy)]
struct DroneIds {
    body: usize,
    qpos_x: usize,
    qvel_x: usize,
    actuator_vx: usize,
}

mod env;

pub use env::SwarmEnv;
