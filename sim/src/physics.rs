//! A MuJoCo model and its data, with the few operations the environments share: dm_control's
//! step ordering, its actuation-free `forward`, the integration state and divergence checks.

use auc_dm_assets::ModelFiles;
use mujoco_rs::mujoco_c::{mjtDisableBit, mjtState, mjtWarning};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use mujoco_rs::prelude::{MjData, MjLogMessage, MjModel, MjtLogLevel, MjtObjBase};
use mujoco_rs::wrappers::mj_auxiliary::MjVfs;

use crate::SimError;

/// `mjSTATE_INTEGRATION`: everything `mj_step` reads (time, qpos, qvel, act, warm start,
/// controls, applied forces, mocap, user data, plugin state).
pub const INTEGRATION_STATE: u32 = mjtState::mjSTATE_INTEGRATION as u32;

/// MuJoCo 3.17's warning names, in `mjtWarning` order (the array length is checked against
/// `mjNWARNING` at compile time).
const WARNING_NAMES: [&str; mjtWarning::mjNWARNING as usize] = [
    "mjWARN_INERTIA",
    "mjWARN_CONTACTFULL",
    "mjWARN_CNSTRFULL",
    "mjWARN_BADQPOS",
    "mjWARN_BADQVEL",
    "mjWARN_BADQACC",
    "mjWARN_BADCTRL",
];

/// Whether MuJoCo's warnings are printed (`auc -v`); see [`route_mujoco_log`].
static SHOW_MUJOCO_WARNINGS: AtomicBool = AtomicBool::new(false);
/// MuJoCo warnings held back since the process started.
static HELD_MUJOCO_WARNINGS: AtomicUsize = AtomicUsize::new(0);

/// Routes MuJoCo's messages through the program: nothing goes to `MUJOCO_LOG.TXT` in the
/// working directory; errors are always printed to standard error (`auc: MuJoCo error: ..`);
/// warnings — the dm_control cheetah's "settotalmass is deprecated" from the compiler, say —
/// only when `show_warnings` is set, and otherwise counted ([`held_mujoco_warnings`]); info
/// messages are dropped.
///
/// # Safety
/// No other thread may use MuJoCo during the call: call it first thing in `main`.
pub unsafe fn route_mujoco_log(show_warnings: bool) {
    use mujoco_rs::prelude::set_log_handler;
    use mujoco_rs::wrappers::mj_logging::{log_config, set_log_config};
    SHOW_MUJOCO_WARNINGS.store(show_warnings, Ordering::Relaxed);
    // SAFETY: the caller guarantees no other thread uses MuJoCo.
    unsafe {
        set_log_config(log_config().with_logto_file(false));
        set_log_handler(mujoco_message);
    }
}

/// MuJoCo warnings held back so far (those [`route_mujoco_log`] did not print).
pub fn held_mujoco_warnings() -> usize {
    HELD_MUJOCO_WARNINGS.load(Ordering::Relaxed)
}

fn mujoco_message(message: &MjLogMessage) {
    let level = match message.level() {
        MjtLogLevel::mjLOG_ERROR => "error",
        MjtLogLevel::mjLOG_WARNING if SHOW_MUJOCO_WARNINGS.load(Ordering::Relaxed) => "warning",
        MjtLogLevel::mjLOG_WARNING => {
            HELD_MUJOCO_WARNINGS.fetch_add(1, Ordering::Relaxed);
            return;
        }
        MjtLogLevel::mjLOG_INFO | MjtLogLevel::mjLOG_DEBUG => return,
    };
    eprintln!("auc: MuJoCo {level}: {}", message.subject().trim());
}

/// A compiled model with one data instance.
#[derive(Debug)]
pub struct Physics {
    data: MjData<Box<MjModel>>,
    warnings_seen: [i32; WARNING_NAMES.len()],
}

impl Physics {
    /// Compiles `files` in a MuJoCo virtual file system, as dm_control compiles an XML string
    /// with its asset dictionary.
    ///
    /// # Errors
    /// [`SimError::ModelLoad`] with MuJoCo's message.
    pub fn from_files(domain: &str, files: &ModelFiles) -> Result<Self, SimError> {
        let load_error = |message: String| SimError::ModelLoad {
            domain: domain.into(),
            message,
        };
        let mut vfs = MjVfs::new();
        vfs.add_from_buffer(&files.main_name, files.main_xml.as_bytes())
            .map_err(|e| load_error(format!("{}: {e}", files.main_name)))?;
        for (name, bytes) in &files.includes {
            vfs.add_from_buffer(name, bytes)
                .map_err(|e| load_error(format!("{name}: {e}")))?;
        }
        let model =
            MjModel::from_xml_vfs(&files.main_name, &vfs).map_err(|e| load_error(e.to_string()))?;
        Ok(Self::from_model(model))
    }

    /// Compiles a self-contained MJCF text.
    ///
    /// # Errors
    /// [`SimError::ModelLoad`] with MuJoCo's message.
    pub fn from_xml_string(domain: &str, xml: &str) -> Result<Self, SimError> {
        let model = MjModel::from_xml_string(xml).map_err(|e| SimError::ModelLoad {
            domain: domain.into(),
            message: e.to_string(),
        })?;
        Ok(Self::from_model(model))
    }

    fn from_model(model: MjModel) -> Self {
        Self {
            data: MjData::new(Box::new(model)),
            warnings_seen: [0; WARNING_NAMES.len()],
        }
    }

    /// The model.
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The data.
    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    /// The data, mutably.
    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// The id of a named element.
    ///
    /// # Errors
    /// [`SimError::MissingElement`].
    pub fn id(&self, domain: &str, kind: MjtObjBase, name: &str) -> Result<usize, SimError> {
        self.model()
            .name_to_id(kind, name)
            .ok_or_else(|| SimError::MissingElement {
                domain: domain.into(),
                kind: kind_name(kind),
                name: name.into(),
            })
    }

    /// `mj_resetData` followed by dm_control's `Physics.reset()` forward pass, which runs with
    /// actuation disabled.
    pub fn reset(&mut self) {
        self.data.reset();
        self.forward_without_actuation();
    }

    /// `mj_forward` with `mjDSBL_ACTUATION` set, as dm_control's `reset`/`after_reset` do.
    pub fn forward_without_actuation(&mut self) {
        let flag = mjtDisableBit::mjDSBL_ACTUATION as i32;
        let old = self.data.model_opt().disableflags;
        self.data.model_opt_mut().disableflags = old | flag;
        self.data.forward();
        self.data.model_opt_mut().disableflags = old;
    }

    /// dm_control's legacy step: `mj_step2` (finishing the step whose `mj_step1` already ran),
    /// `mj_step` for the remaining `n - 1` sub-steps, then `mj_step1`, so that positions,
    /// velocities and the sensors that depend on them are up to date when the reward is read.
    /// (All our models use Euler or implicit integrators, never RK4.)
    pub fn legacy_step(&mut self, n_sub_steps: usize) {
        self.data.step2();
        for _ in 1..n_sub_steps {
            self.data.step();
        }
        self.data.step1();
    }

    /// Fails when MuJoCo raised a warning since the last check (dm_control raises
    /// `PhysicsError` on the same condition).
    ///
    /// # Errors
    /// [`SimError::PhysicsDiverged`] naming the warnings.
    pub fn check_warnings(&mut self) -> Result<(), SimError> {
        let mut raised = Vec::new();
        for ((seen, stat), name) in self
            .warnings_seen
            .iter_mut()
            .zip(self.data.warning())
            .zip(WARNING_NAMES)
        {
            if stat.number > *seen {
                raised.push(name);
            }
            *seen = stat.number;
        }
        if raised.is_empty() {
            Ok(())
        } else {
            Err(SimError::PhysicsDiverged {
                time: self.data.time(),
                warnings: raised.join(", "),
            })
        }
    }

    /// Forgets warnings raised so far.
    pub fn clear_warnings(&mut self) {
        for (seen, stat) in self.warnings_seen.iter_mut().zip(self.data.warning()) {
            *seen = stat.number;
        }
    }

    /// The length of the integration state.
    pub fn integration_state_len(&self) -> usize {
        self.model().state_size(INTEGRATION_STATE)
    }

    /// `mj_getState(.., mjSTATE_INTEGRATION)`.
    pub fn integration_state(&self) -> Vec<f64> {
        self.data.state(INTEGRATION_STATE).into_vec()
    }

    /// Restores an integration state and recomputes everything derived from it as dm_control
    /// leaves it after a reset (a forward pass without actuation), so that the next
    /// [`Self::legacy_step`] continues exactly where the recorded run did.
    ///
    /// # Errors
    /// [`SimError::LengthMismatch`] for a state of the wrong size, [`SimError::NotFinite`] for
    /// NaN or infinite entries.
    pub fn set_integration_state(&mut self, state: &[f64]) -> Result<(), SimError> {
        let expected = self.integration_state_len();
        if state.len() != expected {
            return Err(SimError::LengthMismatch {
                what: "integration state".into(),
                expected,
                got: state.len(),
            });
        }
        check_finite("integration state", state)?;
        self.data
            .set_state(state, INTEGRATION_STATE)
            .map_err(|e| SimError::Config(format!("mj_setState refused the state: {e}")))?;
        self.forward_without_actuation();
        self.clear_warnings();
        Ok(())
    }
}

/// Fails on the first NaN or infinite entry of `values`.
///
/// # Errors
/// [`SimError::NotFinite`] naming the index and value.
pub fn check_finite(what: &str, values: &[f64]) -> Result<(), SimError> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(index) => Err(SimError::NotFinite {
            what: what.into(),
            index,
            value: values[index],
        }),
    }
}

fn kind_name(kind: MjtObjBase) -> &'static str {
    match kind {
        MjtObjBase::mjOBJ_BODY => "body",
        MjtObjBase::mjOBJ_JOINT => "joint",
        MjtObjBase::mjOBJ_GEOM => "geom",
        MjtObjBase::mjOBJ_SITE => "site",
        MjtObjBase::mjOBJ_SENSOR => "sensor",
        MjtObjBase::mjOBJ_ACTUATOR => "actuator",
        _ => "element",
    }
}
