//! The folders setup fills, and the environment variables that override them.
//!
//! ```text
//! .deps/                                   beside the workspace root
//!   wheels/mujoco-3.17.0-*.whl             pip's download, kept as the offline cache
//!   wheels/dm_control-1.0.50-*.whl
//!   mujoco-3.17.0/lib/libmujoco.so.3.17.0  (MUJOCO_DYNAMIC_LINK_DIR overrides the folder)
//!   mujoco-3.17.0/lib/libmujoco.so -> libmujoco.so.3.17.0
//!   dm_control-1.0.50/suite/{walker,cheetah,quadruped}.xml   (AUC_DM_CONTROL_DIR overrides)
//!   dm_control-1.0.50/suite/common/{materials,skybox,visual}.xml
//!   npm/three-0.187.0.tgz                  the npm registry's tarball, kept as the offline cache
//!   three-0.187.0/{three.module.js,three.core.js,LICENSE}   the browser client's 3D library
//! ```

use std::path::{Path, PathBuf};

use crate::{AssetError, DM_CONTROL_VERSION, MUJOCO_VERSION, THREE_VERSION};

/// Names a folder holding `libmujoco.so` (MuJoCo 3.17.0); nothing is downloaded then.
pub const MUJOCO_DIR_VAR: &str = "MUJOCO_DYNAMIC_LINK_DIR";
/// Names an unpacked dm_control package folder (the one holding `suite/`).
pub const DM_CONTROL_DIR_VAR: &str = "AUC_DM_CONTROL_DIR";

/// The dm_control suite files we use, relative to the package folder.
pub const DM_CONTROL_FILES: [&str; 6] = [
    "suite/walker.xml",
    "suite/cheetah.xml",
    "suite/quadruped.xml",
    "suite/common/materials.xml",
    "suite/common/skybox.xml",
    "suite/common/visual.xml",
];

/// The folders of one setup.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// The `.deps` folder.
    pub root: PathBuf,
    /// The folder holding `libmujoco.so`.
    pub mujoco_lib_dir: PathBuf,
    /// The unpacked dm_control package (holds `suite/`).
    pub dm_control_dir: PathBuf,
    /// three.js's ES module build and its licence (the browser client serves them).
    pub three_dir: PathBuf,
}

/// The three.js files the browser client serves, from the npm package's `build/` folder (and
/// its licence).
pub const THREE_FILES: [&str; 3] = ["three.module.js", "three.core.js", "LICENSE"];

impl Layout {
    /// The layout under `root`, ignoring the environment.
    pub fn under(root: impl Into<PathBuf>) -> Self {
        let root = root.into();
        Self {
            mujoco_lib_dir: root.join(format!("mujoco-{MUJOCO_VERSION}")).join("lib"),
            dm_control_dir: root.join(format!("dm_control-{DM_CONTROL_VERSION}")),
            three_dir: root.join(format!("three-{THREE_VERSION}")),
            root,
        }
    }

    /// The layout this process uses: the workspace's `.deps` folder (as compiled in), with each
    /// part overridden by its environment variable where one is set.
    pub fn from_env() -> Self {
        let var = |name: &str| {
            std::env::var_os(name)
                .filter(|v| !v.is_empty())
                .map(PathBuf::from)
        };
        let mut layout = Self::under(default_root());
        if let Some(dir) = var(MUJOCO_DIR_VAR) {
            layout.mujoco_lib_dir = dir;
        }
        if let Some(dir) = var(DM_CONTROL_DIR_VAR) {
            layout.dm_control_dir = dir;
        }
        layout
    }

    /// Whether the MuJoCo folder is the one setup manages (not one the user pointed us at).
    pub fn mujoco_is_managed(&self) -> bool {
        self.mujoco_lib_dir == Self::under(&self.root).mujoco_lib_dir
    }

    /// Whether the dm_control folder is the one setup manages.
    pub fn dm_control_is_managed(&self) -> bool {
        self.dm_control_dir == Self::under(&self.root).dm_control_dir
    }

    /// Where downloaded wheels are kept.
    pub fn wheels_dir(&self) -> PathBuf {
        self.root.join("wheels")
    }

    /// The dm_control `suite` folder.
    pub fn suite_dir(&self) -> PathBuf {
        self.dm_control_dir.join("suite")
    }

    /// Checks that every dm_control file we use is present.
    ///
    /// # Errors
    /// [`AssetError::Missing`] naming the first file that is not there and how to provide it.
    pub fn check_dm_control(&self) -> Result<(), AssetError> {
        first_missing(&self.dm_control_dir, &DM_CONTROL_FILES).map_or(Ok(()), |path| {
            Err(AssetError::Missing {
                what: format!("dm_control {DM_CONTROL_VERSION} model file"),
                path,
                hint: format!(
                    "run `cargo xtask setup` (it downloads the dm-control=={DM_CONTROL_VERSION} \
                     wheel with pip), or set {DM_CONTROL_DIR_VAR} to an unpacked dm_control \
                     package folder"
                ),
            })
        })
    }

    /// Checks that three.js's files are present.
    ///
    /// # Errors
    /// [`AssetError::Missing`] naming the first file that is not there and how to provide it.
    pub fn check_three(&self) -> Result<(), AssetError> {
        first_missing(&self.three_dir, &THREE_FILES).map_or(Ok(()), |path| {
            Err(AssetError::Missing {
                what: format!("three.js {THREE_VERSION} file"),
                path,
                hint: format!(
                    "run `cargo xtask setup` (it downloads three@{THREE_VERSION} from the npm \
                     registry)"
                ),
            })
        })
    }

    /// Checks that `libmujoco.so` is present.
    ///
    /// # Errors
    /// [`AssetError::Missing`] with how to provide it.
    pub fn check_mujoco(&self) -> Result<(), AssetError> {
        let path = self.mujoco_lib_dir.join("libmujoco.so");
        if path.is_file() {
            return Ok(());
        }
        Err(AssetError::Missing {
            what: format!("MuJoCo {MUJOCO_VERSION} shared library"),
            path,
            hint: format!(
                "run `cargo xtask setup` (it downloads the mujoco=={MUJOCO_VERSION} wheel with \
                 pip), or set {MUJOCO_DIR_VAR} to a folder holding libmujoco.so of MuJoCo \
                 {MUJOCO_VERSION}"
            ),
        })
    }
}

/// The first of `files` (relative to `dir`) that is not there.
fn first_missing(dir: &Path, files: &[&str]) -> Option<PathBuf> {
    files.iter().map(|f| dir.join(f)).find(|p| !p.is_file())
}

/// `.deps` beside the workspace root, as this crate was compiled.
fn default_root() -> PathBuf {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().unwrap_or(manifest).join(".deps")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_under_a_root_names_the_versioned_folders() {
        let sut = Layout::under("/x/.deps");
        assert_eq!(sut.mujoco_lib_dir, Path::new("/x/.deps/mujoco-3.17.0/lib"));
        assert_eq!(sut.dm_control_dir, Path::new("/x/.deps/dm_control-1.0.50"));
        assert!(sut.mujoco_is_managed());
        assert!(sut.dm_control_is_managed());
    }

    #[test]
    fn a_missing_model_file_is_named_with_a_remedy() {
        let sut = Layout::under("/nonexistent/.deps");
        let message = sut.check_dm_control().unwrap_err().to_string();
        assert!(message.contains("suite/walker.xml"), "{message}");
        assert!(message.contains("cargo xtask setup"), "{message}");
        assert!(message.contains(DM_CONTROL_DIR_VAR), "{message}");
    }
}
