//! `auc eval table-5-1 --budget quick`: every cell of the table gets a number or `> F`; the files
//! are the same run after run, for one job or two, after a kill and a restart, and from two
//! slices merged.

// Test code: a panic is the failure report.
#![allow(clippy::unwrap_used)]

mod common;

use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn folder(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("auc-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The learner of the pipeline tests (what is checked here does not depend on how well it
/// learns), in a configuration file.
fn config(dir: &Path) -> PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let file = dir.join("config.toml");
    std::fs::write(&file, common::quick_learner()).unwrap();
    file
}

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// `auc eval table-5-1 --budget quick --seed 0` with `extra` into `out`.
fn eval_args(config: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    table_args("table-5-1", config, out, extra)
}

/// `auc eval TABLE --budget quick --seed 0` with `extra` into `out`.
fn table_args(table: &str, config: &Path, out: &Path, extra: &[&str]) -> Vec<String> {
    let policies = repo().join("policies");
    let mut args: Vec<String> = ["eval", table].iter().map(|s| s.to_string()).collect();
    if !extra.contains(&"--budget") {
        args.extend(["--budget".to_string(), "quick".to_string()]);
    }
    if !extra.contains(&"--seed") {
        args.extend(["--seed".to_string(), "0".to_string()]);
    }
    args.push("--config".into());
    args.push(config.display().to_string());
    args.push("--out".into());
    args.push(out.display().to_string());
    args.push("--policies".into());
    args.push(policies.display().to_string());
    args.push("--initial".into());
    args.push(policies.join("initial").display().to_string());
    args.extend(extra.iter().map(|s| s.to_string()));
    args
}

/// `auc` with `args`.
fn auc(args: &[String]) -> std::process::Output {
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::auc(&args)
}

/// `auc eval TABLE` (quick, seed 0 unless `extra` gives one) into `out`, which must succeed:
/// what it printed.
fn eval_table(table: &str, config: &Path, out: &Path, extra: &[&str]) -> String {
    let output = auc(&table_args(table, config, out, extra));
    assert!(output.status.success(), "{}", common::stderr(&output));
    String::from_utf8(output.stdout).unwrap()
}

fn eval(config: &Path, out: &Path, extra: &[&str]) -> String {
    eval_table("table-5-1", config, out, extra)
}

/// `out`'s `table-5-1.json`.
fn table_json(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("table-5-1.json")).unwrap()).unwrap()
}

/// AUC alone on `domain` for four users from `seed`, two jobs, with `extra`: the table's
/// per-user entries.
fn auc_per_user(
    config: &Path,
    out: &Path,
    (domain, seed): (&str, &str),
    extra: &[&str],
) -> Vec<serde_json::Value> {
    let args = [
        extra,
        &[
            "--domains",
            domain,
            "--methods",
            "auc",
            "--users",
            "4",
            "--jobs",
            "2",
            "--seed",
            seed,
        ],
    ]
    .concat();
    eval(config, out, &args);
    table_json(out)["cells"]["AUC"][domain]["per_user"]
        .as_array()
        .unwrap()
        .clone()
}

/// `auc eval table-5-1` into `out`, which must fail saying `says`.
fn refused(config: &Path, out: &Path, extra: &[&str], says: &str) {
    let output = auc(&eval_args(config, out, extra));
    assert!(!output.status.success());
    let stderr = common::stderr(&output);
    assert!(stderr.contains(says), "{stderr}");
}

/// Every file of the evaluation that says what it found (not the wall times, the logs or the
/// configuration it was given): path → bytes.
fn results(out: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(root: &Path, dir: &Path, files: &mut Vec<(String, Vec<u8>)>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.strip_prefix(root).unwrap().display().to_string();
            if name.starts_with("timing")
                || name.starts_with("work")
                || name.starts_with("provenance")
                || name == "lock"
            {
                continue;
            }
            if path.is_dir() {
                walk(root, &path, files);
            } else {
                files.push((name, std::fs::read(&path).unwrap()));
            }
        }
    }
    let mut files = Vec::new();
    walk(out, out, &mut files);
    files.sort();
    files
}

fn assert_same(a: &Path, b: &Path) {
    let (x, y) = (results(a), results(b));
    let names = |f: &[(String, Vec<u8>)]| f.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&x),
        names(&y),
        "{} and {} hold other files",
        a.display(),
        b.display()
    );
    for ((name, p), (_, q)) in x.iter().zip(&y) {
        assert!(
            p == q,
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

const DOMAINS: [&str; 4] = [
    "drone-swarm",
    "walker-walk",
    "cheetah-run",
    "quadruped-walk",
];

const SWARM: &[&str] = &[
    "--domains",
    "drone-swarm",
    "--methods",
    "auc,pebble,sac-user",
];

#[test]
fn the_quick_swarm_table_is_the_same_for_one_job_or_two_after_a_kill_and_from_merged_slices() {
    let root = folder("same");
    let config = config(&root);
    let two = root.join("two");
    let said = eval(&config, &two, &[SWARM, &["--jobs", "2"]].concat());
    assert!(said.contains("tables in"), "{said}");
    let table = table_json(&two);
    assert_eq!(
        table["methods"],
        serde_json::json!(["AUC", "PEBBLE", "SAC on r_user"])
    );
    assert_eq!(table["domains"], serde_json::json!(["drone-swarm"]));
    let tolerance = table["tolerance"]["drone-swarm"].as_f64().unwrap();
    assert!(tolerance >= 0.05, "{table}");
    assert!(table["floor"]["drone-swarm"].as_f64().unwrap() * 1.5 <= tolerance + 1e-12);
    assert!(table["weight"]["drone-swarm"].as_f64().unwrap() > 0.0);
    for method in ["AUC", "PEBBLE", "SAC on r_user"] {
        let cell = &table["cells"][method]["drone-swarm"];
        let user = &cell["per_user"][0];
        // Every method starts from the default PDPs: errors within a few per cent.
        let initial = user["initial_error"].as_f64().unwrap();
        let auc = table["cells"]["AUC"]["drone-swarm"]["per_user"][0]["initial_error"]
            .as_f64()
            .unwrap();
        assert!(
            (initial - auc).abs() < 0.1 * auc,
            "{method} starts at {initial}, AUC at {auc}"
        );
        assert!(
            initial > tolerance,
            "a user starts outside the tolerance: {cell}"
        );
        assert!(user["curve"].as_array().unwrap().len() >= 2, "{cell}");
        assert!(
            cell["mean"].is_number() || cell["over_budget"] == 1,
            "{cell}"
        );
    }

    // One job.
    let one = root.join("one");
    eval(&config, &one, &[SWARM, &["--jobs", "1"]].concat());
    assert_same(&two, &one);

    // Two slices, merged.
    let (s0, s1, merged) = (root.join("s0"), root.join("s1"), root.join("merged"));
    eval(&config, &s0, &[SWARM, &["--shard", "0/2"]].concat());
    eval(&config, &s1, &[SWARM, &["--shard", "1/2"]].concat());
    assert!(
        !s0.join("table-5-1.json").exists(),
        "a slice writes no table"
    );
    let merge = common::auc(&[
        "eval",
        "merge",
        s0.to_str().unwrap(),
        s1.to_str().unwrap(),
        "--out",
        merged.to_str().unwrap(),
    ]);
    assert!(merge.status.success(), "{}", common::stderr(&merge));
    assert_same(&two, &merged);

    // Killed once its first cell is written (and its others are under way), then started again.
    let killed = root.join("killed");
    let args = eval_args(&config, &killed, &[SWARM, &["--jobs", "2"]].concat());
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_auc"))
        .args(&args)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .process_group(0)
        .spawn()
        .unwrap();
    let deadline = Instant::now() + common::watchdog_limit();
    let cells = killed.join("cells");
    let some_cell = || walk_count(&cells) >= 1;
    let mut ended = false;
    while !some_cell() && Instant::now() < deadline {
        if child.try_wait().unwrap().is_some() {
            ended = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The whole group: the evaluation and its running cells.
    let group = format!("-{}", child.id());
    let killed_all = std::process::Command::new("kill")
        .args(["-9", "--", &group])
        .status()
        .unwrap();
    assert!(killed_all.success());
    let _ = child.wait();
    eval(&config, &killed, &[SWARM, &["--jobs", "2"]].concat());
    assert_same(&two, &killed);
    // Both runs are in the provenance: the stopped one with what it planned and ran, not
    // finished; the restart with the rest.
    let provenance: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(killed.join("provenance.json")).unwrap()).unwrap();
    assert_eq!(provenance.len(), 2, "{provenance:?}");
    let count = |entry: &serde_json::Value, key: &str| entry[key].as_u64().unwrap();
    let (stopped, restart) = (&provenance[0], &provenance[1]);
    assert_eq!(count(stopped, "cells_planned"), 3, "{stopped}");
    assert_eq!(stopped["finished"], serde_json::json!(ended), "{stopped}");
    assert_eq!(restart["finished"], serde_json::json!(true), "{restart}");
    assert_eq!(
        count(restart, "cells_run"),
        count(restart, "cells_planned"),
        "{restart}"
    );
    assert!(
        count(stopped, "cells_run") + count(restart, "cells_planned") <= 3,
        "{provenance:?}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// Files under `dir`, at any depth.
fn walk_count(dir: &Path) -> usize {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return 0;
    };
    entries
        .filter_map(Result::ok)
        .map(|e| {
            let p = e.path();
            if p.is_dir() {
                walk_count(&p)
            } else {
                usize::from(p.extension().is_some_and(|x| x == "json"))
            }
        })
        .sum()
}

#[test]
fn every_cell_of_the_quick_table_has_a_number_or_over_budget_on_all_four_domains() {
    let root = folder("all");
    let config = config(&root);
    let out = root.join("out");
    eval(&config, &out, &["--jobs", "2"]);
    let table = table_json(&out);
    let markdown = std::fs::read_to_string(out.join("table-5-1.md")).unwrap();
    for method in ["AUC", "MRN", "SURF", "PEBBLE", "SAC on r_user"] {
        for domain in DOMAINS {
            let cell = &table["cells"][method][domain];
            let users = cell["per_user"]
                .as_array()
                .unwrap_or_else(|| panic!("{method} {domain}: {cell}"));
            assert_eq!(users.len(), 1, "{method} {domain}");
            let over = cell["over_budget"].as_u64().unwrap();
            match cell["mean"].as_f64() {
                Some(mean) => assert!(mean >= 0.0 && over == 0, "{cell}"),
                None => assert_eq!(over, 1, "{cell}"),
            }
            assert!(
                users[0]["best_error"].as_f64().unwrap().is_finite(),
                "{cell}"
            );
        }
        assert!(markdown.contains(&format!("| {method} |")), "{markdown}");
    }
    for domain in DOMAINS {
        assert!(table["tolerance"][domain].as_f64().unwrap() >= 0.05);
        assert!(table["weight"][domain].as_f64().unwrap() > 0.0);
        assert!(out.join(format!("plots/table-5-1-{domain}.svg")).is_file());
    }
    // The thesis's figures beside ours.
    assert!(
        markdown.contains("180.9") && markdown.contains("1030.1"),
        "{markdown}"
    );
    let csv = std::fs::read_to_string(out.join("table-5-1.csv")).unwrap();
    // And the safety term's row, on the swarm only.
    assert_eq!(csv.lines().count(), 1 + 5 * 4 + 1, "{csv}");
    let swarm_only = &table["cells"]["AUC, safety term on"];
    assert!(
        swarm_only["drone-swarm"]["per_user"][0]["best_error"].is_number(),
        "{swarm_only}"
    );
    assert!(swarm_only.get("walker-walk").is_none(), "{swarm_only}");
    for row in ["auc", "auc-safety"] {
        assert!(
            out.join(format!("plots/table-5-1-{row}-drone-swarm-prediction.svg"))
                .is_file()
        );
    }
    // A calibration holds for the policies it was made with: the folder refuses another walker
    // policy by name before anything runs, and so does `auc eval stays-down`.
    let other = root.join("policies");
    copy_dir(&repo().join("policies"), &other);
    let walker = other.join("walker-walk/policy.json");
    let mut text = std::fs::read_to_string(&walker).unwrap();
    text.push(' ');
    std::fs::write(&walker, text).unwrap();
    let mut args = eval_args(&config, &out, &[]);
    let at = args.iter().position(|a| a == "--policies").unwrap();
    args[at + 1] = other.display().to_string();
    args[at + 3] = other.join("initial").display().to_string();
    let says = "calibrated with another behaviour/policy.json of walker-walk";
    let refused = auc(&args);
    assert!(!refused.status.success());
    assert!(
        common::stderr(&refused).contains(says),
        "{}",
        common::stderr(&refused)
    );
    let sd = root.join("sd").display().to_string();
    let from = out.display().to_string();
    let policies = other.display().to_string();
    let output = common::auc(&[
        "eval",
        "stays-down",
        "--from",
        &from,
        "--out",
        &sd,
        "--domains",
        "walker-walk",
        "--policies",
        &policies,
    ]);
    assert!(!output.status.success());
    assert!(
        common::stderr(&output).contains(says),
        "{}",
        common::stderr(&output)
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// `from`'s files, folders included, copied into `to`.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        match path.is_dir() {
            true => copy_dir(&path, &target),
            false => {
                std::fs::copy(&path, &target).unwrap();
            }
        }
    }
}

#[test]
fn an_evaluation_folder_refuses_another_evaluation_and_bad_arguments_are_named() {
    let root = folder("refuse");
    let config = config(&root);
    let out = root.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        out.join("eval.json"),
        r#"{"table":"table-5-1","budget":"quick","seed":7,"users":null}"#,
    )
    .unwrap();
    refused(&config, &out, SWARM, "holds another evaluation");
    // A folder another evaluation is working on (it holds the lock).
    let busy = root.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    let held = std::fs::File::create(busy.join("lock")).unwrap();
    held.try_lock().unwrap();
    refused(&config, &busy, SWARM, "another auc eval is working on");
    drop(held);
    for (bad, says) in [
        (&["--domains", "mars-walk"][..], "mars-walk"),
        (&["--shard", "2/2"][..], "--shard"),
    ] {
        refused(&config, &root.join("x"), bad, says);
    }
    // `auc eval stays-down` flies AUC's runs of a finished evaluation's folder, and says so.
    let stays_down = |extra: &[&str], says: &str| {
        let mut args = vec!["eval", "stays-down", "--out"];
        let out = root.join("sd").display().to_string();
        args.push(&out);
        args.extend(extra);
        let output = common::auc(&args);
        assert!(!output.status.success());
        let stderr = common::stderr(&output);
        assert!(stderr.contains(says), "{stderr}");
    };
    let nowhere = root.join("nowhere").display().to_string();
    stays_down(&["--from", &nowhere], "is not an evaluation's folder");
    let here = out.display().to_string();
    stays_down(&["--from", &here, "--method", "pebble"], "not pebble");
    stays_down(&["--from", &here, "--after", "0"], "--after");
    let sd = root.join("sd").display().to_string();
    let args = ["eval", "while-learning", "--from", &here, "--out", &sd];
    let output = common::auc(&[&args[..], &["--method", "pebble"]].concat());
    assert!(!output.status.success());
    assert!(common::stderr(&output).contains("not pebble"));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn every_cell_of_the_quick_table_5_2_has_a_number_or_over_budget_and_the_ablation_judges_the_start()
{
    let root = folder("t52");
    let config = config(&root);
    let out = root.join("out");
    eval_table("table-5-2", &config, &out, &["--jobs", "2"]);
    let table: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("table-5-2.json")).unwrap()).unwrap();
    let rows = ["AUC", "AUC, segments of the initial behaviour"];
    assert_eq!(table["methods"], serde_json::json!(rows));
    for method in rows {
        for domain in DOMAINS {
            let cell = &table["cells"][method][domain];
            let users = cell["per_user"]
                .as_array()
                .unwrap_or_else(|| panic!("{method} {domain}: {cell}"));
            assert_eq!(users.len(), 1, "{method} {domain}");
            match cell["mean"].as_f64() {
                Some(mean) => assert!(mean >= 0.0, "{cell}"),
                None => assert_eq!(cell["over_budget"], 1, "{cell}"),
            }
        }
    }
    // Both fly the same first episode (the default reference, no feedback yet); after it the
    // ablation's user says something about every episode all the same.
    for domain in ["drone-swarm", "walker-walk"] {
        let curve = |method: &str| {
            table["cells"][method][domain]["per_user"][0]["curve"]
                .as_array()
                .unwrap()
                .clone()
        };
        let (whole, segments) = (curve(rows[0]), curve(rows[1]));
        assert_eq!(whole[0], segments[0], "{domain}: the first episodes differ");
        assert!(segments.len() >= 2, "{domain}: {segments:?}");
        let used: Vec<u64> = segments.iter().map(|p| p[0].as_u64().unwrap()).collect();
        assert!(
            used.windows(2).all(|w| w[1] > w[0]),
            "{domain}: no feedback about segments: {used:?}"
        );
    }
    let markdown = std::fs::read_to_string(out.join("table-5-2.md")).unwrap();
    assert!(
        markdown.contains("403.2") && markdown.contains("509.3"),
        "{markdown}"
    );
    // The Fig. 5.2 view, per row and domain: every PDP's panel.
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for row in ["auc", "auc-segments"] {
        let name = format!("plots/table-5-2-{row}-drone-swarm-prediction.svg");
        let svg = std::fs::read_to_string(out.join(&name)).unwrap();
        assert_eq!(
            svg.matches("<polygon").count(),
            4,
            "{name}: a ± 2σ band per PDP"
        );
        assert!(report.contains(&name), "{report}");
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_perfect_teacher_brings_auc_to_the_swarm_users_target_in_fewer_samples_than_the_default_one() {
    let root = folder("perfect");
    let default = config(&root);
    let perfect = root.join("perfect.toml");
    std::fs::write(
        &perfect,
        common::quick_learner() + "[user]\nname_probability = [1.0]\nmistake = 0.0\nskip = 0.0\n",
    )
    .unwrap();
    let counts = |config: &Path, name: &str| {
        auc_per_user(config, &root.join(name), ("drone-swarm", "1000"), &[])
            .iter()
            .map(|u| u["feedback"].as_u64())
            .collect::<Vec<_>>()
    };
    let (with_perfect, with_default) = (counts(&perfect, "p"), counts(&default, "d"));
    let reached = |c: &[Option<u64>]| c.iter().flatten().count();
    // Within the quick budget's 40 samples: every PDP named, no mistake, no skip (users 1000 to
    // 1003, the evaluation's own; measured: 3 of 4 reach it with the perfect teacher, none with
    // the default one).
    assert!(reached(&with_perfect) >= 2, "{with_perfect:?}");
    assert!(
        reached(&with_perfect) > reached(&with_default),
        "{with_perfect:?} {with_default:?}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_truthful_user_brings_auc_within_tolerance_on_the_swarm_and_the_walker_in_a_bounded_number_of_answers()
 {
    // A user who names every PDP at every query, never errs and never skips — on seeds of this
    // test's own (7000 on; tuning users are from 2000, reported ones from 5000, Table 5.1's
    // from 1000), with the `standard` budget's 1000 samples. Measured with the tests' learner:
    // swarm users 7000–7003 reach τ after 22, 9, 19, 10 samples, walker users 7000–7002 and
    // 7005 (7003 and 7004 start within τ and are replaced) after 33, 12, 35, 45. The bounds
    // leave more than twice that.
    let root = folder("truthful");
    let truthful = root.join("truthful.toml");
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(
        &truthful,
        common::quick_learner() + "[user]\nname_probability = [1.0]\nmistake = 0.0\nskip = 0.0\n",
    )
    .unwrap();
    for (domain, bound) in [("drone-swarm", 60), ("walker-walk", 100)] {
        let out = root.join(domain);
        let users = auc_per_user(&truthful, &out, (domain, "7000"), &["--budget", "standard"]);
        assert_eq!(users.len(), 4, "{domain}: {users:?}");
        // The report says how much of each target the last reference's band covers.
        let report = std::fs::read_to_string(out.join("report.md")).unwrap();
        let row = format!("| AUC | {domain} | ");
        assert!(
            report
                .lines()
                .any(|l| l.starts_with(&row) && l.ends_with(" %; 4) |")),
            "{report}"
        );
        for user in users {
            let samples = user["feedback"].as_u64();
            assert!(
                samples.is_some_and(|n| n <= bound),
                "{domain}: user {} reached τ after {samples:?} samples (bound {bound}); curve {}",
                user["user"],
                user["curve"]
            );
            let curve = user["curve"].as_array().unwrap();
            let error = |point: &serde_json::Value| point[1].as_f64().unwrap();
            assert!(
                error(curve.last().unwrap()) < error(&curve[0]),
                "{domain}: user {}: the error did not fall ({})",
                user["user"],
                user["curve"]
            );
        }
    }
    // Flown again past the reached point (`auc eval stays-down`): the same runs up to the
    // table's stop, then two more evaluations, each climb measured.
    let from = root.join("drone-swarm").display().to_string();
    let sd = root.join("stays-down");
    let policies = repo().join("policies").display().to_string();
    let args = [
        "eval",
        "stays-down",
        "--from",
        &from,
        "--after",
        "2",
        "--policies",
        &policies,
    ];
    let output = common::auc(&[&args[..], &["--out", &sd.display().to_string()]].concat());
    assert!(output.status.success(), "{}", common::stderr(&output));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(sd.join("stays-down.json")).unwrap()).unwrap();
    let swarm = &summary["domains"]["drone-swarm"];
    assert_eq!(
        (swarm["users"].as_u64(), swarm["reached"].as_u64()),
        (Some(4), Some(4)),
        "{swarm}"
    );
    for user in swarm["per_user"].as_array().unwrap() {
        assert_eq!(user["same_as_table"], true, "{user}");
        assert_eq!(user["evaluations_after"], 4, "{user}");
        assert!(user["climb"].as_f64().is_some_and(|c| c >= 0.0), "{user}");
        // The target flown beside it, an error per episode of the run.
        assert_eq!(
            user["target_flown"].as_array().map(Vec::len),
            user["run"]["curve"].as_array().map(Vec::len),
            "{user}"
        );
        // Behind the shield (the default): how often it acted, of the run's control steps.
        let (acted, steps) = (
            user["shield"]["acted"].as_u64(),
            user["shield"]["steps"].as_u64(),
        );
        assert!(steps.is_some_and(|s| s > 0) && acted <= steps, "{user}");
    }
    let counted = |key: &str| {
        swarm["per_user"]
            .as_array()
            .unwrap()
            .iter()
            .map(|u| u["shield"][key].as_u64().unwrap())
            .sum::<u64>()
    };
    assert_eq!(swarm["shield"]["acted"].as_u64(), Some(counted("acted")));
    assert_eq!(swarm["shield"]["steps"].as_u64(), Some(counted("steps")));
    assert!(
        std::fs::read_to_string(sd.join("stays-down.md"))
            .unwrap()
            .contains("| drone-swarm |")
    );
    // Their collisions beside the default PDPs' over the same episodes (`auc eval
    // while-learning`): a user each, as many episodes as its run flew.
    let wl = root.join("while-learning");
    let args = [
        "eval",
        "while-learning",
        "--from",
        &from,
        "--policies",
        &policies,
    ];
    let output = common::auc(&[&args[..], &["--out", &wl.display().to_string()]].concat());
    assert!(output.status.success(), "{}", common::stderr(&output));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(wl.join("while-learning.json")).unwrap()).unwrap();
    let users = summary["per_user"].as_array().unwrap();
    assert_eq!(users.len(), 4, "{summary}");
    let as_safe = users
        .iter()
        .filter(|u| u["run"].as_u64() <= u["defaults"].as_u64())
        .count();
    assert_eq!(summary["as_safe"].as_u64(), Some(as_safe as u64));
    for user in users {
        let cell: serde_json::Value = serde_json::from_slice(
            &std::fs::read(
                root.join("drone-swarm/cells/auc/drone-swarm")
                    .join(format!("user-{}.json", user["user"])),
            )
            .unwrap(),
        )
        .unwrap();
        assert_eq!(user["episodes"], cell["episodes_or_labelled"], "{user}");
        assert_eq!(user["run"], cell["collisions"], "{user}");
    }
    let _ = std::fs::remove_dir_all(&root);
}
