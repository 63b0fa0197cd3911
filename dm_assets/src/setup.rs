//! Fetching the two wheels with pip and unpacking the files we use.
//!
//! Idempotent: every step is skipped when its result is already there, so a second run does no
//! I/O beyond a few `stat`s. Files are written to a temporary name and renamed into place, so an
//! interrupted run never leaves a half-written library behind.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::layout::{DM_CONTROL_DIR_VAR, DM_CONTROL_FILES, MUJOCO_DIR_VAR, THREE_FILES};
use crate::{AssetError, DM_CONTROL_VERSION, Layout, MUJOCO_VERSION, THREE_VERSION};

/// How to fetch wheels.
#[derive(Debug, Clone)]
pub struct Fetcher {
    /// The Python interpreter whose pip downloads (`python3` by default).
    pub python: PathBuf,
}

impl Default for Fetcher {
    fn default() -> Self {
        Self {
            python: std::env::var_os("PYTHON").map_or_else(|| "python3".into(), PathBuf::from),
        }
    }
}

/// What [`ensure`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Report {
    /// Lines saying what was fetched, unpacked or found.
    pub lines: Vec<String>,
    /// What could not be set up and is needed only by a part (three.js, for the browser
    /// client): said always, and setup goes on.
    pub warnings: Vec<String>,
}

/// Makes sure the MuJoCo library and the dm_control models are where `layout` says.
///
/// A folder the user named through the environment is only checked, never written.
///
/// # Errors
/// [`AssetError::Fetch`] when a wheel is neither cached nor downloadable (the message says which
/// file is missing and how to provide it), [`AssetError::Wheel`] when a wheel lacks a member,
/// [`AssetError::Missing`] when a user-named folder lacks a file, [`AssetError::Io`] otherwise.
pub fn ensure(layout: &Layout, fetcher: &Fetcher) -> Result<Report, AssetError> {
    let mut report = Report::default();
    ensure_mujoco(layout, fetcher, &mut report)?;
    ensure_dm_control(layout, fetcher, &mut report)?;
    // Only the browser client needs three.js: without it everything else still works, and
    // `auc client --web` says what is missing.
    if let Err(e) = ensure_three(layout, fetcher, &mut report) {
        report
            .warnings
            .push(format!("three.js (for `auc client --web` only): {e}"));
    }
    Ok(report)
}

/// The npm registry's tarball of three.js and its `dist.integrity` (sha-512, base64).
const THREE_TARBALL: &str = "https://registry.npmjs.org/three/-/three-0.187.0.tgz";
const THREE_SHA512: &str =
    "Qiu7R+Cmh8CstZsY1uJOSWnVlfo7ZtNLV7mF8Jltk3LB3AtDu9cRZlcnRKkAk8Y4z6KKw35z7Y7Urd7jWY8etA==";

fn ensure_three(layout: &Layout, fetcher: &Fetcher, report: &mut Report) -> Result<(), AssetError> {
    if layout.check_three().is_err() {
        let tarball = three_tarball(layout, fetcher)?;
        let members: Vec<(String, PathBuf)> = THREE_FILES
            .iter()
            .map(|file| {
                let inside = if *file == "LICENSE" {
                    format!("package/{file}")
                } else {
                    format!("package/build/{file}")
                };
                (inside, layout.three_dir.join(file))
            })
            .collect();
        unpack_tarball(&tarball, &members)?;
        report.lines.push(format!(
            "three.js: unpacked {} files into {}",
            members.len(),
            layout.three_dir.display()
        ));
    }
    report.lines.push(format!(
        "three.js {THREE_VERSION}: {}",
        layout.three_dir.display()
    ));
    Ok(())
}

/// Whether `bytes` are the tarball the registry published.
fn is_three_tarball(bytes: &[u8]) -> bool {
    use base64::Engine as _;
    use sha2::Digest as _;
    base64::engine::general_purpose::STANDARD.encode(sha2::Sha512::digest(bytes)) == THREE_SHA512
}

/// The cached three.js tarball, downloading it first where needed (with Python's `urllib`: the
/// interpreter that fetches the wheels), and checked against the registry's checksum.
fn three_tarball(layout: &Layout, fetcher: &Fetcher) -> Result<PathBuf, AssetError> {
    let dir = layout.root.join("npm");
    let path = dir.join(format!("three-{THREE_VERSION}.tgz"));
    let manual = format!(
        "to provide it by hand, download {THREE_TARBALL} where there is network and copy it to {}",
        path.display()
    );
    if let Ok(bytes) = std::fs::read(&path) {
        if is_three_tarball(&bytes) {
            return Ok(path);
        }
        let _ = std::fs::remove_file(&path);
    }
    std::fs::create_dir_all(&dir).map_err(|e| AssetError::io("creating", &dir, e))?;
    let partial = dir.join(format!(
        "three-{THREE_VERSION}.tgz.part{}",
        std::process::id()
    ));
    let output = Command::new(&fetcher.python)
        .args([
            "-c",
            "import sys, urllib.request; urllib.request.urlretrieve(sys.argv[1], sys.argv[2])",
            THREE_TARBALL,
        ])
        .arg(&partial)
        .output()
        .map_err(|e| {
            AssetError::Fetch(format!(
                "cannot run {} to download {THREE_TARBALL} ({e}); {manual}",
                fetcher.python.display()
            ))
        })?;
    if !output.status.success() {
        let _ = std::fs::remove_file(&partial);
        let stderr = String::from_utf8_lossy(&output.stderr);
        let last = stderr.lines().last().unwrap_or("");
        return Err(AssetError::Fetch(format!(
            "could not download {THREE_TARBALL} ({}: {last}); {manual}",
            output.status
        )));
    }
    let bytes = std::fs::read(&partial).map_err(|e| AssetError::io("reading", &partial, e))?;
    if !is_three_tarball(&bytes) {
        let _ = std::fs::remove_file(&partial);
        return Err(AssetError::Fetch(format!(
            "{THREE_TARBALL} arrived with another sha-512 than the registry publishes; {manual}"
        )));
    }
    std::fs::rename(&partial, &path).map_err(|e| AssetError::io("renaming", &path, e))?;
    Ok(path)
}

/// Extracts `members` (name in the archive → destination) from a gzipped tarball.
///
/// # Errors
/// [`AssetError::Wheel`] when the file is not a gzipped tarball or lacks a member;
/// [`AssetError::Io`] on write failures.
pub fn unpack_tarball(tarball: &Path, members: &[(String, PathBuf)]) -> Result<(), AssetError> {
    let error = |message: String| AssetError::Wheel {
        path: tarball.to_path_buf(),
        message,
    };
    let file = std::fs::File::open(tarball).map_err(|e| AssetError::io("opening", tarball, e))?;
    let mut archive = tar::Archive::new(flate2::read::GzDecoder::new(file));
    let mut found = vec![None; members.len()];
    for entry in archive.entries().map_err(|e| error(e.to_string()))? {
        let mut entry = entry.map_err(|e| error(e.to_string()))?;
        let name = entry
            .path()
            .map_err(|e| error(e.to_string()))?
            .to_string_lossy()
            .into_owned();
        if let Some(i) = members.iter().position(|(m, _)| *m == name) {
            let mut bytes = Vec::new();
            entry
                .read_to_end(&mut bytes)
                .map_err(|e| error(format!("reading {name}: {e}")))?;
            found[i] = Some(bytes);
        }
    }
    for ((member, destination), bytes) in members.iter().zip(found) {
        let bytes = bytes.ok_or_else(|| error(format!("no member {member}")))?;
        write_atomically(destination, &bytes)?;
    }
    Ok(())
}

fn ensure_mujoco(
    layout: &Layout,
    fetcher: &Fetcher,
    report: &mut Report,
) -> Result<(), AssetError> {
    if !layout.mujoco_is_managed() {
        layout.check_mujoco()?;
        report.lines.push(format!(
            "MuJoCo: using {} ({MUJOCO_DIR_VAR})",
            layout.mujoco_lib_dir.display()
        ));
        return Ok(());
    }
    let versioned = layout
        .mujoco_lib_dir
        .join(format!("libmujoco.so.{MUJOCO_VERSION}"));
    let link = layout.mujoco_lib_dir.join("libmujoco.so");
    if !versioned.is_file() {
        let wheel = wheel(layout, fetcher, &MUJOCO_WHEEL)?;
        let member = format!("mujoco/libmujoco.so.{MUJOCO_VERSION}");
        unpack(&wheel, &[(member.as_str(), versioned.clone())])?;
        report
            .lines
            .push(format!("MuJoCo: unpacked {}", versioned.display()));
    }
    if !link.is_file() {
        let _ = std::fs::remove_file(&link);
        let target = format!("libmujoco.so.{MUJOCO_VERSION}");
        std::os::unix::fs::symlink(&target, &link)
            .map_err(|e| AssetError::io("linking", &link, e))?;
        report
            .lines
            .push(format!("MuJoCo: linked {} -> {target}", link.display()));
    }
    report.lines.push(format!(
        "MuJoCo {MUJOCO_VERSION}: {}",
        layout.mujoco_lib_dir.display()
    ));
    Ok(())
}

fn ensure_dm_control(
    layout: &Layout,
    fetcher: &Fetcher,
    report: &mut Report,
) -> Result<(), AssetError> {
    if !layout.dm_control_is_managed() {
        layout.check_dm_control()?;
        report.lines.push(format!(
            "dm_control: using {} ({DM_CONTROL_DIR_VAR})",
            layout.dm_control_dir.display()
        ));
        return Ok(());
    }
    if layout.check_dm_control().is_err() {
        let wheel = wheel(layout, fetcher, &DM_CONTROL_WHEEL)?;
        let members: Vec<(String, PathBuf)> = DM_CONTROL_FILES
            .iter()
            .map(|file| {
                (
                    format!("dm_control/{file}"),
                    layout.dm_control_dir.join(file),
                )
            })
            .collect();
        let members: Vec<(&str, PathBuf)> = members
            .iter()
            .map(|(m, p)| (m.as_str(), p.clone()))
            .collect();
        unpack(&wheel, &members)?;
        report.lines.push(format!(
            "dm_control: unpacked {} model files into {}",
            members.len(),
            layout.dm_control_dir.display()
        ));
    }
    report.lines.push(format!(
        "dm_control {DM_CONTROL_VERSION}: {}",
        layout.dm_control_dir.display()
    ));
    Ok(())
}

/// A wheel we fetch.
struct WheelSpec {
    /// pip's requirement.
    requirement: &'static str,
    /// The wheel file-name prefix (`mujoco-3.17.0-`).
    prefix: &'static str,
    /// Whether the wheel is platform-specific (needs pip's `--platform` and `--python-version`).
    binary: bool,
}

const MUJOCO_WHEEL: WheelSpec = WheelSpec {
    requirement: "mujoco==3.17.0",
    prefix: "mujoco-3.17.0-",
    binary: true,
};

const DM_CONTROL_WHEEL: WheelSpec = WheelSpec {
    requirement: "dm-control==1.0.50",
    prefix: "dm_control-1.0.50-",
    binary: false,
};

/// The platform tag of the MuJoCo wheel for this machine; the C library inside does not depend
/// on the Python version, so we always ask for the CPython 3.11 wheel.
fn pip_platform_args() -> Vec<String> {
    let arch = std::env::consts::ARCH;
    [
        "--platform",
        &format!("manylinux_2_28_{arch}"),
        "--python-version",
        "3.11",
        "--implementation",
        "cp",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

/// The cached wheel, downloading it first where needed.
fn wheel(layout: &Layout, fetcher: &Fetcher, spec: &WheelSpec) -> Result<PathBuf, AssetError> {
    let dir = layout.wheels_dir();
    if let Some(found) = cached_wheel(&dir, spec.prefix)? {
        return Ok(found);
    }
    std::fs::create_dir_all(&dir).map_err(|e| AssetError::io("creating", &dir, e))?;
    let mut command = Command::new(&fetcher.python);
    command
        .args([
            "-m",
            "pip",
            "download",
            "--no-deps",
            "--only-binary=:all:",
            "--disable-pip-version-check",
            "--dest",
        ])
        .arg(&dir)
        .arg(spec.requirement);
    if spec.binary {
        command.args(pip_platform_args());
    }
    let manual = manual_fetch_hint(spec, &dir);
    let output = command.output().map_err(|e| {
        AssetError::Fetch(format!(
            "cannot run {} to download {} ({e}); {manual}",
            fetcher.python.display(),
            spec.requirement
        ))
    })?;
    if !output.status.success() {
        let stderr = String::from_utf8_lossy(&output.stderr);
        let tail: Vec<&str> = stderr.lines().rev().take(3).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        return Err(AssetError::Fetch(format!(
            "pip could not download {} ({}: {}); {manual}",
            spec.requirement,
            output.status,
            tail.join(" | ")
        )));
    }
    cached_wheel(&dir, spec.prefix)?.ok_or_else(|| {
        AssetError::Fetch(format!(
            "pip reported success but no {}*.whl is in {}; {manual}",
            spec.prefix,
            dir.display()
        ))
    })
}

fn manual_fetch_hint(spec: &WheelSpec, dir: &Path) -> String {
    let platform = if spec.binary {
        format!(" {}", pip_platform_args().join(" "))
    } else {
        String::new()
    };
    let fallback = if spec.binary {
        format!(
            "or set {MUJOCO_DIR_VAR} to a folder holding libmujoco.so of MuJoCo {MUJOCO_VERSION}"
        )
    } else {
        format!(
            "or set {DM_CONTROL_DIR_VAR} to an unpacked dm_control {DM_CONTROL_VERSION} package folder"
        )
    };
    format!(
        "to provide it by hand, run `python3 -m pip download --no-deps --only-binary=:all:{platform} \
         {}` where there is network and copy the {}*.whl into {}, {fallback}",
        spec.requirement,
        spec.prefix,
        dir.display()
    )
}

fn cached_wheel(dir: &Path, prefix: &str) -> Result<Option<PathBuf>, AssetError> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(AssetError::io("listing", dir, e)),
    };
    let mut found: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(".whl"))
        })
        .collect();
    found.sort();
    Ok(found.pop())
}

/// Extracts `members` (archive name → destination) from a wheel.
///
/// # Errors
/// [`AssetError::Wheel`] when the file is not a zip or lacks a member; [`AssetError::Io`] on
/// write failures.
pub fn unpack(wheel: &Path, members: &[(&str, PathBuf)]) -> Result<(), AssetError> {
    let wheel_error = |message: String| AssetError::Wheel {
        path: wheel.to_path_buf(),
        message,
    };
    let file = std::fs::File::open(wheel).map_err(|e| AssetError::io("opening", wheel, e))?;
    let mut archive = zip::ZipArchive::new(file).map_err(|e| wheel_error(e.to_string()))?;
    for (member, destination) in members {
        let mut entry = archive
            .by_name(member)
            .map_err(|e| wheel_error(format!("no member {member}: {e}")))?;
        let mut bytes = Vec::with_capacity(usize::try_from(entry.size()).unwrap_or(0));
        entry
            .read_to_end(&mut bytes)
            .map_err(|e| wheel_error(format!("reading {member}: {e}")))?;
        write_atomically(destination, &bytes)?;
    }
    Ok(())
}

fn write_atomically(destination: &Path, bytes: &[u8]) -> Result<(), AssetError> {
    let parent = destination.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| AssetError::io("creating", parent, e))?;
    let mut temporary = destination.as_os_str().to_owned();
    temporary.push(format!(".part{}", std::process::id()));
    let temporary = PathBuf::from(temporary);
    std::fs::write(&temporary, bytes).map_err(|e| AssetError::io("writing", &temporary, e))?;
    std::fs::rename(&temporary, destination).map_err(|e| AssetError::io("renaming", destination, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("auc-setup-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        dir
    }

    fn fake_dm_control_wheel(path: &Path) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        let mut zip = zip::ZipWriter::new(std::fs::File::create(path).unwrap());
        for file in DM_CONTROL_FILES {
            zip.start_file(
                format!("dm_control/{file}"),
                zip::write::SimpleFileOptions::default(),
            )
            .unwrap();
            zip.write_all(format!("<mujoco model=\"{file}\"/>").as_bytes())
                .unwrap();
        }
        zip.finish().unwrap();
    }

    #[test]
    fn a_cached_wheel_is_unpacked_without_running_pip_and_a_second_run_does_nothing() {
        let root = scratch("cached");
        let layout = Layout::under(&root);
        fake_dm_control_wheel(
            &layout
                .wheels_dir()
                .join("dm_control-1.0.50-py3-none-any.whl"),
        );
        let no_python = Fetcher {
            python: "/nonexistent/python3".into(),
        };
        let mut report = Report::default();
        ensure_dm_control(&layout, &no_python, &mut report).unwrap();
        assert!(layout.check_dm_control().is_ok());
        let text = std::fs::read_to_string(layout.suite_dir().join("walker.xml")).unwrap();
        assert_eq!(text, "<mujoco model=\"suite/walker.xml\"/>");

        let mut again = Report::default();
        ensure_dm_control(&layout, &no_python, &mut again).unwrap();
        assert!(
            again.lines.iter().all(|l| !l.contains("unpacked")),
            "{again:?}"
        );
        std::fs::remove_dir_all(root).unwrap();
    }

    #[test]
    fn without_network_or_cache_the_error_names_the_wheel_and_how_to_provide_it() {
        let root = scratch("offline");
        let layout = Layout::under(&root);
        let no_python = Fetcher {
            python: "/nonexistent/python3".into(),
        };
        let message = ensure(&layout, &no_python).unwrap_err().to_string();
        assert!(message.contains("mujoco==3.17.0"), "{message}");
        assert!(message.contains("pip download"), "{message}");
        assert!(
            message.contains(&layout.wheels_dir().display().to_string()),
            "{message}"
        );
        assert!(message.contains(MUJOCO_DIR_VAR), "{message}");
        let _ = std::fs::remove_dir_all(root);
    }

    #[test]
    fn a_wheel_without_the_member_is_refused_by_member_name() {
        let root = scratch("member");
        let wheel = root.join("w.whl");
        fake_dm_control_wheel(&wheel);
        let message = unpack(&wheel, &[("mujoco/libmujoco.so.3.17.0", root.join("lib"))])
            .unwrap_err()
            .to_string();
        assert!(
            message.contains("no member mujoco/libmujoco.so.3.17.0"),
            "{message}"
        );
        std::fs::remove_dir_all(root).unwrap();
    }

    #[test]
    fn a_user_named_mujoco_folder_without_the_library_is_reported_not_filled() {
        let root = scratch("user");
        let mut layout = Layout::under(&root);
        layout.mujoco_lib_dir = root.join("elsewhere");
        let message = ensure(&layout, &Fetcher::default())
            .unwrap_err()
            .to_string();
        assert!(message.contains("elsewhere/libmujoco.so"), "{message}");
        assert!(!root.join("wheels").exists());
    }

    #[test]
    fn a_cached_three_tarball_of_other_bytes_is_not_trusted_and_the_error_says_how_to_provide_it() {
        let root = scratch("three");
        let layout = Layout::under(&root);
        let cached = root.join("npm").join("three-0.187.0.tgz");
        std::fs::create_dir_all(cached.parent().unwrap()).unwrap();
        std::fs::write(&cached, b"not the registry's tarball").unwrap();
        let no_python = Fetcher {
            python: "/nonexistent/python3".into(),
        };
        let message = ensure_three(&layout, &no_python, &mut Report::default())
            .unwrap_err()
            .to_string();
        assert!(message.contains(THREE_TARBALL), "{message}");
        assert!(message.contains(&cached.display().to_string()), "{message}");
        assert!(!cached.exists(), "the bad copy is thrown away");
        assert!(layout.check_three().is_err());
        std::fs::remove_dir_all(root).unwrap();
    }

    #[test]
    fn a_tarball_is_unpacked_by_member_and_one_without_the_member_is_refused_by_name() {
        let root = scratch("tarball");
        std::fs::create_dir_all(&root).unwrap();
        let path = root.join("t.tgz");
        let gz = flate2::write::GzEncoder::new(
            std::fs::File::create(&path).unwrap(),
            flate2::Compression::default(),
        );
        let mut builder = tar::Builder::new(gz);
        let body = b"export const REVISION = '187';";
        let mut header = tar::Header::new_gnu();
        header.set_size(body.len() as u64);
        header.set_mode(0o644);
        header.set_cksum();
        builder
            .append_data(&mut header, "package/build/three.core.js", &body[..])
            .unwrap();
        builder.into_inner().unwrap().finish().unwrap();
        let out = root.join("out").join("three.core.js");
        unpack_tarball(
            &path,
            &[("package/build/three.core.js".into(), out.clone())],
        )
        .unwrap();
        assert_eq!(std::fs::read(&out).unwrap(), body);
        let message = unpack_tarball(&path, &[("package/LICENSE".into(), root.join("L"))])
            .unwrap_err()
            .to_string();
        assert!(message.contains("no member package/LICENSE"), "{message}");
        std::fs::remove_dir_all(root).unwrap();
    }

    #[test]
    fn without_three_js_setup_goes_on_and_says_what_only_the_browser_client_lacks() {
        let root = scratch("no-three");
        let layout = Layout::under(&root);
        std::fs::create_dir_all(&layout.mujoco_lib_dir).unwrap();
        for name in ["libmujoco.so.3.17.0", "libmujoco.so"] {
            std::fs::write(layout.mujoco_lib_dir.join(name), b"").unwrap();
        }
        for file in DM_CONTROL_FILES {
            let path = layout.dm_control_dir.join(file);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, b"<mujoco/>").unwrap();
        }
        let no_python = Fetcher {
            python: "/nonexistent/python3".into(),
        };
        let report = ensure(&layout, &no_python).unwrap();
        assert_eq!(report.warnings.len(), 1, "{report:?}");
        assert!(
            report.warnings[0].contains("auc client --web"),
            "{report:?}"
        );
        assert!(report.warnings[0].contains(THREE_TARBALL), "{report:?}");
        std::fs::remove_dir_all(root).unwrap();
    }
}
