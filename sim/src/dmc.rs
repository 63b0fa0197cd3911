//! `walker-walk`, `cheetah-run` and `quadruped-walk` exactly as dm_control 1.0.50 computes them.
//!
//! What is reproduced, and how:
//! * **Model**: the suite XML compiled from memory with its `common/` includes
//!   ([`auc_dm_assets::dmc`]), the quadruped walk variant derived as `make_model` does.
//! * **Control step**: `n_sub_steps = round(control_timestep / timestep)`, applied with
//!   dm_control's legacy ordering ([`Physics::legacy_step`]); the reward and observation are read
//!   after the closing `mj_step1`.
//! * **Episode length**: dm_control's float arithmetic, `time_limit / (timestep · n_sub_steps)`,
//!   compared with the step count (1000 control steps for all three).
//! * **Reset**: `reset(seed)` is the first `env.reset()` of
//!   `suite.load(domain, task, task_kwargs={"random": seed})` — NumPy's `RandomState(seed)`
//!   driving the same draws in the same order, with the same `mj_resetData`/`mj_forward`
//!   (actuation disabled) sequence around them.
//! * **Observation**: dm_control's observation dictionary flattened in its key order.
//! * **Reward**: `rewards.tolerance` with the same operations.
//!
//! Actions are written to `ctrl` unclipped, as dm_control does; MuJoCo clamps them to each
//! actuator's control range.

use auc_dm_assets::{DmcTask, Layout};
use auc_domains::Domain;
use auc_domains::dmc::DmcPhysics;
use mujoco_rs::mujoco_c::{mjtJoint, mjtSensor};
use mujoco_rs::prelude::MjtObjBase;

use crate::env::{EnvSpec, Episode, ModelSizes, SafetyMetrics, Step, check_action};
use crate::numpy::{self, RandomState};
use crate::physics::Physics;
use crate::rewards::{DEFAULT_VALUE_AT_MARGIN, Sigmoid, tolerance};
use crate::{Env, SimError};

/// Walker's `_STAND_HEIGHT`.
const WALKER_STAND_HEIGHT: f64 = 1.2;

/// The addresses a task reads on every step, looked up once.
#[derive(Debug, Clone)]
enum Reader {
    Walker {
        torso: usize,
        speed_adr: usize,
    },
    Cheetah {
        speed_adr: usize,
    },
    Quadruped {
        torso: usize,
        velocimeter_adr: usize,
        hinge_qpos: Vec<usize>,
        hinge_qvel: Vec<usize>,
        /// (address, dim) of accelerometer and gyro sensors, by sensor id.
        imu: Vec<(usize, usize)>,
        /// (address, dim) of force and torque sensors, by sensor id.
        force_torque: Vec<(usize, usize)>,
        root_qpos_adr: usize,
    },
}

/// A DeepMind Control Suite task.
#[derive(Debug)]
pub struct DmcEnv {
    task: DmcTask,
    /// dm_control's constants of the task.
    constants: DmcPhysics,
    physics: Physics,
    reader: Reader,
    spec: EnvSpec,
    /// dm_control's `_step_limit` (a float).
    step_limit: f64,
    episode: Episode,
}

impl DmcEnv {
    /// Builds `domain`'s task from the assets setup laid out.
    ///
    /// # Errors
    /// [`SimError::NotDmc`] for a domain that is not a DeepMind Control task;
    /// [`SimError::Asset`] when the models are missing; [`SimError::ModelLoad`] or
    /// [`SimError::MissingElement`] when a model is not what the task expects.
    pub fn new(domain: Domain, layout: &Layout) -> Result<Self, SimError> {
        let c = domain.dmc().ok_or(SimError::NotDmc {
            domain: domain.name(),
        })?;
        let task = c.task;
        let files = auc_dm_assets::dmc::model_files(task, layout)?;
        let physics = Physics::from_files(task.name(), &files)?;
        let reader = Reader::new(task, &physics)?;
        let timestep = physics.model().opt().timestep;
        // dm_control's `compute_n_steps`.
        let n_sub_steps = c
            .control_timestep
            .map_or(1, |control| (control / timestep).round() as usize);
        let step_limit = c.time_limit / (timestep * n_sub_steps as f64);
        let nu = physics.model().ffi().nu as usize;
        let action_bounds = physics
            .model()
            .actuator_ctrlrange()
            .iter()
            .map(|r| (r[0], r[1]))
            .collect();
        let mut env = Self {
            task,
            constants: c,
            reader,
            spec: EnvSpec {
                domain: domain.name(),
                observation_dim: 0,
                observation_layout: Vec::new(),
                action_dim: nu,
                action_meaning: "actuator controls (ctrl), clamped by MuJoCo to each control range",
                action_bounds,
                pdps: domain.pdps(0),
                timestep,
                n_sub_steps,
                control_timestep: timestep * n_sub_steps as f64,
                episode_steps: step_limit.ceil() as usize,
                model_sizes: ModelSizes::of(&physics),
                integration_state_len: physics.integration_state_len(),
            },
            physics,
            step_limit,
            episode: Episode::default(),
        };
        env.spec.observation_layout = env.observation_layout();
        env.spec.observation_dim = env.spec.observation_layout.iter().map(|(_, n)| n).sum();
        Ok(env)
    }

    /// The task.
    pub fn task(&self) -> DmcTask {
        self.task
    }

    fn observation_layout(&self) -> Vec<(String, usize)> {
        let m = self.physics.model().ffi();
        let (nbody, nq, nv, na) = (
            m.nbody as usize,
            m.nq as usize,
            m.nv as usize,
            m.na as usize,
        );
        let named = |pairs: &[(&str, usize)]| {
            pairs
                .iter()
                .map(|(name, n)| ((*name).to_string(), *n))
                .collect()
        };
        match &self.reader {
            Reader::Walker { .. } => named(&[
                ("orientations", 2 * (nbody - 1)),
                ("height", 1),
                ("velocity", nv),
            ]),
            Reader::Cheetah { .. } => named(&[("position", nq - 1), ("velocity", nv)]),
            Reader::Quadruped {
                hinge_qpos,
                imu,
                force_torque,
                ..
            } => named(&[
                ("egocentric_state", 2 * hinge_qpos.len() + na),
                ("torso_velocity", 3),
                ("torso_upright", 1),
                ("imu", imu.iter().map(|(_, d)| d).sum()),
                ("force_torque", force_torque.iter().map(|(_, d)| d).sum()),
            ]),
        }
    }

    fn initialize_episode(&mut self, random: &mut RandomState) -> Result<(), SimError> {
        match &self.reader {
            Reader::Walker { .. } => randomize_limited_and_rotational_joints(
                &mut self.physics,
                random,
                self.task.name(),
            )?,
            Reader::Cheetah { .. } => {
                let model = self.physics.model();
                let limited: Vec<(usize, [f64; 2])> = (0..model.ffi().njnt as usize)
                    .filter(|&j| model.jnt_limited()[j])
                    .map(|j| (model.jnt_qposadr()[j] as usize, model.jnt_range()[j]))
                    .collect();
                let data = self.physics.data_mut();
                for (adr, [low, high]) in limited {
                    data.qpos_mut()[adr] = random.uniform(low, high);
                }
                // "Stabilize the model before the actual simulation."
                self.physics.legacy_step(200);
                self.physics.check_warnings()?;
                self.physics.data_mut().set_time(0.0);
            }
            Reader::Quadruped { root_qpos_adr, .. } => {
                let root = *root_qpos_adr;
                let mut orientation = [0.0; 4];
                for q in &mut orientation {
                    *q = random.standard_normal();
                }
                let norm = numpy::norm(&orientation);
                for q in &mut orientation {
                    *q /= norm;
                }
                self.find_non_contacting_height(root, orientation)?;
            }
        }
        Ok(())
    }

    /// dm_control's `_find_non_contacting_height`: from z = 0, rise in 1 cm increments until the
    /// reset configuration has no contacts.
    fn find_non_contacting_height(
        &mut self,
        root: usize,
        orientation: [f64; 4],
    ) -> Result<(), SimError> {
        let mut z = 0.0;
        for _ in 0..=10_000 {
            self.physics.reset();
            let qpos = self.physics.data_mut().qpos_mut();
            qpos[root..root + 3].copy_from_slice(&[0.0, 0.0, z]);
            qpos[root + 3..root + 7].copy_from_slice(&orientation);
            self.physics.forward_without_actuation();
            // dm_control swallows the PhysicsError a full contact buffer raises here.
            if self.physics.data().ncon() == 0 {
                return Ok(());
            }
            z += 0.01;
        }
        Err(SimError::Config(
            "failed to find a non-contacting configuration".into(),
        ))
    }

    fn read_observation(&self, out: &mut Vec<f64>) {
        out.clear();
        let data = self.physics.data();
        match &self.reader {
            Reader::Walker { torso, .. } => {
                for xmat in &data.xmat()[1..] {
                    out.extend_from_slice(&[xmat[0], xmat[2]]);
                }
                out.push(data.xpos()[*torso][2]);
                out.extend_from_slice(data.qvel());
            }
            Reader::Cheetah { .. } => {
                out.extend_from_slice(&data.qpos()[1..]);
                out.extend_from_slice(data.qvel());
            }
            Reader::Quadruped {
                torso,
                velocimeter_adr,
                hinge_qpos,
                hinge_qvel,
                imu,
                force_torque,
                ..
            } => {
                out.extend(hinge_qpos.iter().map(|&a| data.qpos()[a]));
                out.extend(hinge_qvel.iter().map(|&a| data.qvel()[a]));
                out.extend_from_slice(data.act());
                out.extend_from_slice(&data.sensordata()[*velocimeter_adr..*velocimeter_adr + 3]);
                out.push(data.xmat()[*torso][8]);
                let sensors = data.sensordata();
                for &(adr, dim) in imu {
                    out.extend_from_slice(&sensors[adr..adr + dim]);
                }
                for &(adr, dim) in force_torque {
                    out.extend(sensors[adr..adr + dim].iter().map(|&v| numpy::asinh(v)));
                }
            }
        }
    }

    /// The forward velocity the task reward reads.
    fn speed(&self) -> f64 {
        let sensors = self.physics.data().sensordata();
        match &self.reader {
            Reader::Walker { speed_adr, .. } | Reader::Cheetah { speed_adr } => sensors[*speed_adr],
            Reader::Quadruped {
                velocimeter_adr, ..
            } => sensors[*velocimeter_adr],
        }
    }

    /// The task reward's posture factor, the part that does not depend on speed: walker's
    /// stand reward `(3·standing + upright)/4`, quadruped's upright reward, and 1 for the
    /// cheetah (whose reward is speed alone).
    pub fn posture(&self) -> f64 {
        let data = self.physics.data();
        match &self.reader {
            Reader::Walker { torso, .. } => {
                let standing = tolerance(
                    data.xpos()[*torso][2],
                    (WALKER_STAND_HEIGHT, f64::INFINITY),
                    WALKER_STAND_HEIGHT / 2.0,
                    Sigmoid::Gaussian,
                    DEFAULT_VALUE_AT_MARGIN,
                );
                let upright = (1.0 + data.xmat()[*torso][8]) / 2.0;
                (3.0 * standing + upright) / 4.0
            }
            Reader::Cheetah { .. } => 1.0,
            Reader::Quadruped { torso, .. } => {
                // `_upright_reward(physics)` with deviation_angle = 0: cos(deg2rad(0)) = 1.
                let deviation = 1.0;
                tolerance(
                    data.xmat()[*torso][8],
                    (deviation, f64::INFINITY),
                    1.0 + deviation,
                    Sigmoid::Linear,
                    0.0,
                )
            }
        }
    }

    /// The forward velocity the task reward reads (the domain's PDP).
    pub fn forward_speed(&self) -> f64 {
        self.speed()
    }

    fn reward(&self) -> f64 {
        let speed = self.speed();
        let target = self.constants.target_speed;
        match &self.reader {
            Reader::Walker { .. } => {
                let move_reward = tolerance(
                    speed,
                    (target, f64::INFINITY),
                    target / 2.0,
                    Sigmoid::Linear,
                    0.5,
                );
                self.posture() * (5.0 * move_reward + 1.0) / 6.0
            }
            Reader::Cheetah { .. } => {
                tolerance(speed, (target, f64::INFINITY), target, Sigmoid::Linear, 0.0)
            }
            Reader::Quadruped { .. } => {
                let move_reward =
                    tolerance(speed, (target, f64::INFINITY), target, Sigmoid::Linear, 0.5);
                self.posture() * move_reward
            }
        }
    }

    fn begin_episode(&mut self) -> Vec<f64> {
        self.physics.clear_warnings();
        self.episode.begin();
        self.observation()
    }
}

impl Reader {
    fn new(task: DmcTask, physics: &Physics) -> Result<Self, SimError> {
        let domain = task.name();
        let sensor_adr = |name: &str| -> Result<usize, SimError> {
            let id = physics.id(domain, MjtObjBase::mjOBJ_SENSOR, name)?;
            Ok(physics.model().sensor_adr()[id] as usize)
        };
        let body = |name: &str| physics.id(domain, MjtObjBase::mjOBJ_BODY, name);
        Ok(match task {
            DmcTask::WalkerWalk => Self::Walker {
                torso: body("torso")?,
                speed_adr: sensor_adr("torso_subtreelinvel")?,
            },
            DmcTask::CheetahRun => Self::Cheetah {
                speed_adr: sensor_adr("torso_subtreelinvel")?,
            },
            DmcTask::QuadrupedWalk => {
                let model = physics.model();
                let hinges: Vec<usize> = (0..model.ffi().njnt as usize)
                    .filter(|&j| model.jnt_type()[j] == mjtJoint::mjJNT_HINGE)
                    .collect();
                let sensors_of = |types: &[mjtSensor]| -> Vec<(usize, usize)> {
                    (0..model.ffi().nsensor as usize)
                        .filter(|&s| types.contains(&model.sensor_type()[s]))
                        .map(|s| {
                            (
                                model.sensor_adr()[s] as usize,
                                model.sensor_dim()[s] as usize,
                            )
                        })
                        .collect()
                };
                let root = physics.id(domain, MjtObjBase::mjOBJ_JOINT, "root")?;
                Self::Quadruped {
                    torso: body("torso")?,
                    velocimeter_adr: sensor_adr("velocimeter")?,
                    hinge_qpos: hinges
                        .iter()
                        .map(|&j| model.jnt_qposadr()[j] as usize)
                        .collect(),
                    hinge_qvel: hinges
                        .iter()
                        .map(|&j| model.jnt_dofadr()[j] as usize)
                        .collect(),
                    imu: sensors_of(&[mjtSensor::mjSENS_GYRO, mjtSensor::mjSENS_ACCELEROMETER]),
                    force_torque: sensors_of(&[mjtSensor::mjSENS_FORCE, mjtSensor::mjSENS_TORQUE]),
                    root_qpos_adr: model.jnt_qposadr()[root] as usize,
                }
            }
        })
    }
}

/// dm_control's `randomizers.randomize_limited_and_rotational_joints` for the joint types our
/// models have: limited hinges and slides uniform within their range, unlimited hinges uniform
/// in `[-π, π]`, unlimited slides untouched.
fn randomize_limited_and_rotational_joints(
    physics: &mut Physics,
    random: &mut RandomState,
    domain: &str,
) -> Result<(), SimError> {
    let model = physics.model();
    let mut draws = Vec::new();
    for j in 0..model.ffi().njnt as usize {
        let adr = model.jnt_qposadr()[j] as usize;
        let limited = model.jnt_limited()[j];
        let [low, high] = model.jnt_range()[j];
        match (model.jnt_type()[j], limited) {
            (mjtJoint::mjJNT_HINGE | mjtJoint::mjJNT_SLIDE, true) => draws.push((adr, low, high)),
            (mjtJoint::mjJNT_HINGE, false) => {
                draws.push((adr, -std::f64::consts::PI, std::f64::consts::PI));
            }
            (mjtJoint::mjJNT_SLIDE, false) => {}
            (other, _) => {
                return Err(SimError::Config(format!(
                    "{domain}: joint {j} has type {other:?}, which the reset does not randomise"
                )));
            }
        }
    }
    let qpos = physics.data_mut().qpos_mut();
    for (adr, low, high) in draws {
        qpos[adr] = random.uniform(low, high);
    }
    Ok(())
}

impl Env for DmcEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, SimError> {
        let mut random = RandomState::from_seed(seed)?;
        // `Environment.reset`: `with physics.reset_context(): task.initialize_episode(physics)`.
        self.physics.reset();
        self.initialize_episode(&mut random)?;
        self.physics.forward_without_actuation();
        Ok(self.begin_episode())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, SimError> {
        self.episode.check_running()?;
        check_action(&self.spec, action)?;
        self.physics.data_mut().ctrl_mut().copy_from_slice(action);
        self.physics.legacy_step(self.spec.n_sub_steps);
        if let Err(e) = self.physics.check_warnings() {
            self.episode.abort();
            return Err(e);
        }
        let reward = self.reward();
        let mut observation = Vec::with_capacity(self.spec.observation_dim);
        self.read_observation(&mut observation);
        let done = (self.episode.steps() + 1) as f64 >= self.step_limit;
        self.episode.advance(done);
        Ok(Step {
            observation,
            reward,
            pdps: vec![self.speed()],
            safety: SafetyMetrics::NOT_APPLICABLE,
            done,
        })
    }

    fn observation(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.spec.observation_dim);
        self.read_observation(&mut out);
        out
    }

    fn pdps(&self) -> Vec<f64> {
        vec![self.speed()]
    }

    fn restore(&mut self, state: &[f64]) -> Result<Vec<f64>, SimError> {
        self.physics.set_integration_state(state)?;
        Ok(self.begin_episode())
    }

    fn physics(&self) -> &Physics {
        &self.physics
    }
}
