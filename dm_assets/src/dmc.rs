//! The DeepMind Control Suite tasks we use, as in-memory model files.
//!
//! dm_control compiles every suite model from an XML string plus an asset dictionary holding
//! `./common/*.xml`. [`ModelFiles`] is that pair; `sim` puts it into a MuJoCo VFS and compiles it
//! the same way, so the compiled model is the one dm_control compiles.

use std::fmt;
use std::str::FromStr;

use crate::{AssetError, Layout};

/// A DeepMind Control Suite task of AUC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DmcTask {
    /// `walker` domain, `walk` task.
    WalkerWalk,
    /// `cheetah` domain, `run` task.
    CheetahRun,
    /// `quadruped` domain, `walk` task.
    QuadrupedWalk,
}

impl DmcTask {
    /// All tasks, in a fixed order.
    pub const ALL: [Self; 3] = [Self::WalkerWalk, Self::CheetahRun, Self::QuadrupedWalk];

    /// The name we use (`walker-walk`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::WalkerWalk => "walker-walk",
            Self::CheetahRun => "cheetah-run",
            Self::QuadrupedWalk => "quadruped-walk",
        }
    }

    /// The suite XML file of the domain.
    pub fn suite_file(self) -> &'static str {
        match self {
            Self::WalkerWalk => "walker.xml",
            Self::CheetahRun => "cheetah.xml",
            Self::QuadrupedWalk => "quadruped.xml",
        }
    }
}

impl fmt::Display for DmcTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for DmcTask {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|task| task.name() == s)
            .ok_or_else(|| format!("unknown DeepMind Control task '{s}'"))
    }
}

/// A model as a main MJCF text plus the files it includes, all in memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModelFiles {
    /// The name the main file has in the virtual file system.
    pub main_name: String,
    /// The main MJCF text.
    pub main_xml: String,
    /// Included files: (name as the main file refers to it, contents).
    pub includes: Vec<(String, Vec<u8>)>,
}

/// The common files every suite model includes, named as the models include them.
const COMMON_FILES: [&str; 3] = ["materials.xml", "skybox.xml", "visual.xml"];

/// dm_control's `quadruped._DEFAULT_TIME_LIMIT * quadruped._WALK_SPEED`: the walk task's floor
/// size.
pub const QUADRUPED_WALK_FLOOR_SIZE: f64 = 20.0 * 0.5;

/// Reads the model files of `task` from the layout's dm_control folder.
///
/// # Errors
/// [`AssetError::Missing`] when setup has not run, [`AssetError::Io`] when a file cannot be read,
/// [`AssetError::Mjcf`] when `quadruped.xml` lacks an element the walk variant removes.
pub fn model_files(task: DmcTask, layout: &Layout) -> Result<ModelFiles, AssetError> {
    layout.check_dm_control()?;
    let suite = layout.suite_dir();
    let read = |path: std::path::PathBuf| {
        std::fs::read(&path).map_err(|source| AssetError::io("reading", path, source))
    };
    let raw = read(suite.join(task.suite_file()))?;
    let raw = String::from_utf8(raw).map_err(|e| AssetError::Mjcf {
        file: task.suite_file().into(),
        message: format!("not UTF-8: {e}"),
    })?;
    let main_xml = match task {
        DmcTask::WalkerWalk | DmcTask::CheetahRun => raw,
        DmcTask::QuadrupedWalk => quadruped_walk_xml(&raw, QUADRUPED_WALK_FLOOR_SIZE)?,
    };
    let includes = COMMON_FILES
        .iter()
        .map(|name| {
            Ok((
                format!("common/{name}"),
                read(suite.join("common").join(name))?,
            ))
        })
        .collect::<Result<Vec<_>, AssetError>>()?;
    Ok(ModelFiles {
        main_name: task.suite_file().into(),
        main_xml,
        includes,
    })
}

/// Derives the quadruped *walk* model from `quadruped.xml` as dm_control 1.0.50's
/// `quadruped.make_model(floor_size=...)` does with its other arguments left at their defaults:
/// the floor becomes `floor_size × floor_size`, and the four walls, the ball, the target site,
/// the terrain geom and every rangefinder sensor are removed.
///
/// Elements are cut out of the original text, so every number the compiler reads is the
/// original string (dm_control edits the lxml tree and serialises it; the compiled model is the
/// same).
///
/// # Errors
/// [`AssetError::Mjcf`] when the text is not XML or an element to remove is missing.
pub fn quadruped_walk_xml(raw: &str, floor_size: f64) -> Result<String, AssetError> {
    let mjcf_error = |message: String| AssetError::Mjcf {
        file: "quadruped.xml".into(),
        message,
    };
    let doc = roxmltree::Document::parse(raw).map_err(|e| mjcf_error(e.to_string()))?;
    let find = |tag: &str, name: &str| {
        doc.descendants()
            .find(|n| n.has_tag_name(tag) && n.attribute("name") == Some(name))
            .ok_or_else(|| mjcf_error(format!("no <{tag} name=\"{name}\">")))
    };

    let mut cuts: Vec<(std::ops::Range<usize>, String)> = Vec::new();
    let floor = find("geom", "floor")?;
    let size = floor
        .attribute_node("size")
        .ok_or_else(|| mjcf_error("the floor geom has no size".into()))?;
    // Python formats the float as f'{floor_size} {floor_size} .5'.
    let size_text = format!(
        "{} {} .5",
        python_float(floor_size),
        python_float(floor_size)
    );
    cuts.push((size.range_value(), size_text));
    for wall in ["wall_px", "wall_py", "wall_nx", "wall_ny"] {
        cuts.push((find("geom", wall)?.range(), String::new()));
    }
    cuts.push((find("body", "ball")?.range(), String::new()));
    cuts.push((find("site", "target")?.range(), String::new()));
    cuts.push((find("geom", "terrain")?.range(), String::new()));
    for rangefinder in doc.descendants().filter(|n| n.has_tag_name("rangefinder")) {
        cuts.push((rangefinder.range(), String::new()));
    }

    cuts.sort_by_key(|(range, _)| range.start);
    let mut out = String::with_capacity(raw.len());
    let mut at = 0;
    for (range, replacement) in cuts {
        if range.start < at {
            return Err(mjcf_error("overlapping edits".into()));
        }
        out.push_str(&raw[at..range.start]);
        out.push_str(&replacement);
        at = range.end;
    }
    out.push_str(&raw[at..]);
    Ok(out)
}

/// Formats a float as Python's `str(float)` does for the values we write (integral values keep
/// a `.0`).
fn python_float(value: f64) -> String {
    if value.fract() == 0.0 && value.abs() < 1e16 {
        format!("{value:.1}")
    } else {
        format!("{value}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINI_QUADRUPED: &str = r#"<mujoco model="quadruped">
  <worldbody>
    <geom name="floor" type="plane" size="15 15 .5"/>
    <geom name="wall_px" type="plane" size="1 15 .5"/>
    <geom name="wall_py" type="plane" size="1 15 .5"/>
    <geom name="wall_nx" type="plane" size="1 15 .5"/>
    <geom name="wall_ny" type="plane" size="1 15 .5"/>
    <site name="target" type="cylinder" size=".4 .06"/>
    <geom name="terrain" type="hfield" hfield="terrain"/>
    <body name="torso"><freejoint name="root"/><geom size=".1"/><site name="rf_00"/></body>
    <body name="ball" pos="0 0 3"><freejoint name="ball_root"/><geom size=".15"/></body>
  </worldbody>
  <sensor>
    <velocimeter name="velocimeter" site="rf_00"/>
    <rangefinder name="rf_00" site="rf_00"/>
    <rangefinder name="rf_01" site="rf_00"/>
  </sensor>
</mujoco>"#;

    #[test]
    fn the_walk_variant_keeps_the_body_and_drops_walls_ball_target_terrain_and_rangefinders() {
        let sut = quadruped_walk_xml(MINI_QUADRUPED, 10.0).unwrap();
        assert!(
            sut.contains(r#"<geom name="floor" type="plane" size="10.0 10.0 .5"/>"#),
            "{sut}"
        );
        for gone in ["wall_", "ball", "\"target\"", "terrain", "<rangefinder"] {
            assert!(!sut.contains(gone), "{gone} is still in {sut}");
        }
        assert!(sut.contains(r#"<velocimeter name="velocimeter""#));
        assert!(
            sut.contains(r#"<site name="rf_00"/>"#),
            "rangefinder sites stay, as in dm_control"
        );
        roxmltree::Document::parse(&sut).unwrap();
    }

    #[test]
    fn a_quadruped_without_its_ball_is_refused_by_name() {
        let without_ball = MINI_QUADRUPED.replace(r#"name="ball""#, r#"name="sphere""#);
        let message = quadruped_walk_xml(&without_ball, 10.0)
            .unwrap_err()
            .to_string();
        assert!(message.contains(r#"<body name="ball">"#), "{message}");
    }

    #[test]
    fn python_floats_keep_their_trailing_zero() {
        assert_eq!(python_float(10.0), "10.0");
        assert_eq!(python_float(2.5), "2.5");
    }

    #[test]
    fn task_names_parse_and_unknown_names_are_refused() {
        for task in DmcTask::ALL {
            assert_eq!(task.name().parse::<DmcTask>(), Ok(task));
        }
        assert!("walker-run".parse::<DmcTask>().is_err());
    }
}
