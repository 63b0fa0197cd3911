//! The swarm as an [`Env`]: episodes of the plant from a seeded layout, PDPs from actions,
//! the safety metrics of each step.

#[allow(unused_imports)]
use super::*;

/// The drone-swarm environment.
#[derive(Debug)]
pub struct SwarmEnv {
    config: SwarmConfig,
    physics: Physics,
    drones: Vec<DroneIds>,
    spec: EnvSpec,
    pdps: SwarmPdps,
    positions: Vec<[f64; 2]>,
    scratch: Scratch,
    episode: Episode,
}

impl SwarmEnv {
    /// Builds the swarm model from its configuration.
    ///
    /// # Errors
    /// [`SimError::Asset`] for an invalid layout, [`SimError::Config`] for invalid settings,
    /// [`SimError::ModelLoad`] if MuJoCo refuses the generated model.
    pub fn new(config: SwarmConfig) -> Result<Self, SimError> {
        if config.n_sub_steps == 0 || config.episode_steps == 0 {
            return Err(SimError::Config(
                "n_sub_steps and episode_steps must be at least 1".into(),
            ));
        }
        let xml = config.layout.mjcf()?;
        let physics = Physics::from_xml_string(DOMAIN, &xml)?;
        let mut drones = Vec::with_capacity(config.layout.n_drones);
        for i in 0..config.layout.n_drones {
            let joint = physics.id(DOMAIN, MjtObjBase::mjOBJ_JOINT, &format!("drone_{i}_x"))?;
            drones.push(DroneIds {
                body: physics.id(DOMAIN, MjtObjBase::mjOBJ_BODY, &format!("drone_{i}"))?,
                qpos_x: physics.model().jnt_qposadr()[joint] as usize,
                qvel_x: physics.model().jnt_dofadr()[joint] as usize,
                actuator_vx: physics.id(
                    DOMAIN,
                    MjtObjBase::mjOBJ_ACTUATOR,
                    &format!("drone_{i}_vx"),
                )?,
            });
        }
        let pdp_specs = pdp_specs(config.layout.n_drones);
        let defaults: Vec<f64> = pdp_specs.iter().map(|p| p.default).collect();
        let pdps = SwarmPdps::from_vector(&defaults, &pdp_specs)?;
        let timestep = config.layout.timestep;
        let n = config.layout.n_drones;
        let spec = EnvSpec {
            domain: DOMAIN,
            observation_dim: 4 * n,
            observation_layout: vec![("drones (x, y, vx, vy) each".into(), 4 * n)],
            action_dim: pdp_specs.len(),
            action_meaning: "the PDP vector the potential-field plant runs with",
            action_bounds: pdp_specs.iter().map(|p| (p.low, p.high)).collect(),
            pdps: pdp_specs,
            timestep,
            n_sub_steps: config.n_sub_steps,
            control_timestep: timestep * config.n_sub_steps as f64,
            episode_steps: config.episode_steps,
            model_sizes: ModelSizes::of(&physics),
            integration_state_len: physics.integration_state_len(),
        };
        Ok(Self {
            positions: vec![[0.0; 2]; n],
            scratch: Scratch::default(),
            config,
            physics,
            drones,
            spec,
            pdps,
            episode: Episode::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SwarmConfig {
        &self.config
    }

    /// The drones' planar positions now.
    pub fn positions(&self) -> &[[f64; 2]] {
        &self.positions
    }

    /// How many drones are within the goal radius now.
    pub fn drones_at_goal(&self) -> usize {
        let goal = self.config.layout.goal;
        self.positions
            .iter()
            .filter(|p| norm(sub(goal, **p)) <= self.config.layout.goal_radius)
            .count()
    }

    /// Whether every drone is within the goal radius (arrival ends an episode).
    pub fn arrived(&self) -> bool {
        self.drones_at_goal() == self.positions.len()
    }

    fn plant(&self) -> Plant<'_> {
        Plant {
            layout: &self.config.layout,
            gains: &self.config.gains,
        }
    }

    fn read_positions(&mut self) {
        let xpos = self.physics.data().xpos();
        for (p, d) in self.positions.iter_mut().zip(&self.drones) {
            *p = [xpos[d.body][0], xpos[d.body][1]];
        }
    }

    fn mean_goal_distance(&self) -> f64 {
        let goal = self.config.layout.goal;
        self.positions
            .iter()
            .map(|p| norm(sub(goal, *p)))
            .sum::<f64>()
            / self.positions.len() as f64
    }

    /// The PDPs measured from the swarm's geometry ([`Plant::geometry`]), each clamped into its
    /// PDP's range (a clearance beyond the obstacle threshold's range reads as its top: no
    /// obstacle near).
    fn measured(&self) -> Vec<f64> {
        self.plant()
            .geometry(&self.positions, &self.pdps)
            .iter()
            .zip(&self.spec.pdps)
            .map(|(v, spec)| v.clamp(spec.low, spec.high))
            .collect()
    }

    /// The PDPs the swarm runs with (the last action; the defaults after a reset).
    pub fn applied(&self) -> Vec<f64> {
        self.pdps.to_vector()
    }

    fn begin_episode(&mut self) -> Vec<f64> {
        self.read_positions();
        self.physics.clear_warnings();
        self.episode.begin();
        self.observation()
    }
}

impl Env for SwarmEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Vec<f64>, SimError> {
        let mut random = RandomState::from_seed(seed)?;
        let jitter = self.config.start_jitter;
        self.physics.reset();
        let qpos = self.physics.data_mut().qpos_mut();
        for d in &self.drones {
            qpos[d.qpos_x] = random.uniform(-jitter, jitter);
            qpos[d.qpos_x + 1] = random.uniform(-jitter, jitter);
        }
        self.physics.data_mut().forward();
        self.physics.check_warnings()?;
        let defaults: Vec<f64> = self.spec.pdps.iter().map(|p| p.default).collect();
        self.pdps = SwarmPdps::from_vector(&defaults, &self.spec.pdps)?;
        Ok(self.begin_episode())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, SimError> {
        self.episode.check_running()?;
        check_action(&self.spec, action)?;
        let pdps = SwarmPdps::from_vector(action, &self.spec.pdps)?;
        self.pdps = pdps;
        let before = self.mean_goal_distance();
        let plant = Plant {
            layout: &self.config.layout,
            gains: &self.config.gains,
        };
        plant.commanded_velocities_with(&self.positions, &pdps, &mut self.scratch);
        let ctrl = self.physics.data_mut().ctrl_mut();
        for (d, v) in self.drones.iter().zip(&self.scratch.velocities) {
            ctrl[d.actuator_vx] = v[0];
            ctrl[d.actuator_vx + 1] = v[1];
        }
        self.physics.legacy_step(self.config.n_sub_steps);
        if let Err(e) = self.physics.check_warnings() {
            self.episode.abort();
            return Err(e);
        }
        self.read_positions();
        let safety = self.plant().safety(&self.positions);
        let reward = before
            - self.mean_goal_distance()
            - self.config.collision_penalty * f64::from(safety.collisions);
        let done = self.arrived() || self.episode.steps() + 1 >= self.config.episode_steps;
        self.episode.advance(done);
        Ok(Step {
            observation: self.observation(),
            reward,
            pdps: self.measured(),
            safety,
            done,
        })
    }

    fn observation(&self) -> Vec<f64> {
        let qvel = self.physics.data().qvel();
        let mut out = Vec::with_capacity(self.spec.observation_dim);
        for (p, d) in self.positions.iter().zip(&self.drones) {
            out.extend_from_slice(&[p[0], p[1], qvel[d.qvel_x], qvel[d.qvel_x + 1]]);
        }
        out
    }

    fn pdps(&self) -> Vec<f64> {
        self.measured()
    }

    fn restore(&mut self, state: &[f64]) -> Result<Vec<f64>, SimError> {
        self.physics.set_integration_state(state)?;
        Ok(self.begin_episode())
    }

    fn physics(&self) -> &Physics {
        &self.physics
    }
}
