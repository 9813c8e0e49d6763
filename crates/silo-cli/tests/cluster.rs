//! Sweeps in slices and on a real Slurm: `silo run --points`, `silo collect`, `silo status`,
//! `silo submit --slurm` (and `--resume`, `--dry-run`).
//!
//! The Slurm tests need a running single-node cluster (`scripts/slurm-local.sh up`, which
//! `.ci/run` does): without one they say so and pass, unless `SILO_REQUIRE_SLURM=1` (set by
//! `.ci/run`), when they fail.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

mod common;
use common::{silo, tmp};

/// Four points (two heights × two seeds), a few seconds each on one core.
const SWEPT: &str = r#"import "std/paper2018.silo"
experiment swept {
  grains { count = 40 }
  stage settle { until time > 0.02 s }
  stage lower : custom {
    duration = 0.01 s
    probe wall_forces every 100 steps
    probe wall_profile bin = 1 cm every 2000 steps
    hook on_stage_start = rhai { set_base_velocity(-0.5 * (grains / 40.0)); }
  }
  sweep { grains.count = [40, 60]; seed = [1, 2] }
}
"#;

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Every Parquet file below `dir`, relative to it, sorted.
fn tables(dir: &Path) -> Vec<PathBuf> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(base, &p, out);
            } else if p.extension().is_some_and(|x| x == "parquet") {
                out.push(p.strip_prefix(base).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// The sweep of SWEPT run by `silo run` on one machine: the reference (made once).
fn reference() -> PathBuf {
    static REF: Mutex<Option<PathBuf>> = Mutex::new(None);
    let mut r = REF.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = &*r {
        return p.clone();
    }
    let d = tmp("reference");
    std::fs::write(d.join("s.silo"), SWEPT).unwrap();
    let out = d.join("out");
    let (code, _, err) = silo(&[
        "run",
        s(&d.join("s.silo")),
        "--out",
        s(&out),
        "--backend",
        "cpu",
        "--threads",
        "1",
    ]);
    assert_eq!(code, 0, "{err}");
    let root = out.join("swept");
    *r = Some(root.clone());
    root
}

/// Same tables, byte for byte, as the reference run (`expect`: how many of its points).
fn assert_same_tables(root: &Path, points: &[usize]) {
    let reference = reference();
    let want: Vec<PathBuf> = tables(&reference)
        .into_iter()
        .filter(|p| {
            p.to_str() == Some("summary.parquet")
                || points
                    .iter()
                    .any(|k| p.starts_with(format!("point_{k:04}")))
        })
        .collect();
    let got: Vec<PathBuf> = tables(root)
        .into_iter()
        .filter(|p| !p.starts_with("slurm"))
        .collect();
    assert_eq!(got, want, "the folders hold different tables");
    for t in &want {
        let (a, b) = (
            std::fs::read(reference.join(t)).unwrap(),
            std::fs::read(root.join(t)).unwrap(),
        );
        assert!(a == b, "{} differs from the local run's", t.display());
    }
}

/// Summary rows in a summary.parquet.
fn rows(p: &Path) -> usize {
    let f = std::fs::File::open(p).unwrap();
    parquet::file::reader::SerializedFileReader::new(f)
        .map(|r| {
            use parquet::file::reader::FileReader;
            r.metadata().file_metadata().num_rows() as usize
        })
        .unwrap()
}

/// Points run as slices into one folder, side by side, never write the sweep's summary (so
/// they cannot erase each other's rows); `silo collect` merges them into exactly the summary
/// a whole-sweep run writes, and says which points are missing until all are there.
#[test]
fn slices_never_clobber_and_collect_merges_them() {
    let d = tmp("slices");
    let f = d.join("s.silo");
    std::fs::write(&f, SWEPT).unwrap();
    let out = d.join("out");
    let root = out.join("swept");
    let run = |spec: &str| {
        let (code, _, err) = silo(&[
            "run",
            s(&f),
            "--out",
            s(&out),
            "--backend",
            "cpu",
            "--threads",
            "1",
            "--points",
            spec,
        ]);
        assert_eq!(code, 0, "{err}");
        assert!(err.contains("silo collect"), "{err}");
    };
    // Two slices at once, as two array tasks would run.
    std::thread::scope(|sc| {
        sc.spawn(|| run("0,3"));
        sc.spawn(|| run("1..=1"));
    });
    assert!(
        !root.join("summary.parquet").exists(),
        "a slice wrote the sweep's summary"
    );
    // Point 2 is missing: collect writes what there is and says so (exit 1).
    let (code, _, err) = silo(&["collect", s(&root)]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("collected 3 of 4"), "{err}");
    assert!(err.contains("point_0002 (not started)"), "{err}");
    assert_eq!(rows(&root.join("summary.parquet")), 3);
    let (code, out_s, _) = silo(&["status", s(&root)]);
    assert_eq!(code, 0, "nothing failed: {out_s}");
    assert!(
        out_s.contains("3 completed") && out_s.contains("1 not started"),
        "{out_s}"
    );
    run("2..3");
    let (code, _, err) = silo(&["collect", s(&out)]);
    assert_eq!(code, 0, "{err}");
    assert_same_tables(&root, &[0, 1, 2, 3]);
    // Bad slices are refused with the experiment's range.
    for (spec, why) in [
        ("4", "out of range"),
        ("2..2", "empty range"),
        ("1,,2", "empty"),
        ("a..3", "not a point number"),
    ] {
        let (code, _, err) = silo(&["run", s(&f), "--out", s(&out), "--points", spec]);
        assert_eq!(code, 2, "{spec}: {err}");
        assert!(
            err.contains(why) && err.contains("4 sweep points"),
            "{spec}: {err}"
        );
    }
}

/// `--dry-run` prints a batch script bash accepts, with the `#SBATCH` lines asked for and the
/// time limit from the plan, and submits and writes nothing. Needs no Slurm.
#[test]
fn dry_run_prints_a_valid_batch_script() {
    let d = tmp("dry");
    let f = d.join("s.silo");
    std::fs::write(&f, SWEPT).unwrap();
    let out = d.join("out");
    let (code, script, err) = silo(&[
        "submit",
        s(&f),
        "--slurm",
        "--out",
        s(&out),
        "--dry-run",
        "--points-per-task",
        "3",
        "--max-parallel",
        "2",
        "--partition",
        "gpu",
        "--account",
        "proj42",
        "--time",
        "1-02:00:00",
        "--gpus-per-task",
        "1",
        "--sbatch-arg=--qos=long",
        "--set",
        "stage.lower.duration=0.02 s",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("4 points in an array of 2 tasks"), "{err}");
    let array = script.split("# ---- merge job").next().unwrap();
    for line in [
        "#SBATCH --array=0-1%2",
        "#SBATCH --partition=gpu",
        "#SBATCH --account=proj42",
        "#SBATCH --time=1-02:00:00",
        "#SBATCH --gpus-per-task=1",
        "#SBATCH --qos=long",
        "slices=(0..=2 3)",
        "--backend cuda",
        "--set 'stage.lower.duration=0.02 s'",
    ] {
        assert!(array.contains(line), "no `{line}` in\n{array}");
    }
    let p = d.join("array.sh");
    std::fs::write(&p, array).unwrap();
    let ok = Command::new("bash").arg("-n").arg(&p).status().unwrap();
    assert!(ok.success(), "bash -n rejects\n{array}");
    assert!(!out.exists(), "a dry run wrote {}", out.display());
    // Without --time: the plan's price at the documented rate, doubled, plus 10 minutes.
    let (code, script, err) = silo(&["submit", s(&f), "--slurm", "--out", s(&out), "--dry-run"]);
    assert_eq!(code, 0, "{err}");
    assert!(script.contains("#SBATCH --time=00:1"), "{script}");
    assert!(script.contains("--backend cpu"), "{script}");
    // No scheduler named, or a file with errors: refused, nothing written.
    let (code, _, err) = silo(&["submit", s(&f), "--out", s(&out)]);
    assert_eq!(code, 2);
    assert!(err.contains("--slurm"), "{err}");
    let (code, _, err) = silo(&[
        "submit",
        s(&f),
        "--slurm",
        "--out",
        s(&out),
        "--set",
        "grains.cont=3",
    ]);
    assert_ne!(code, 0);
    assert!(err.contains("nothing was submitted"), "{err}");
    assert!(!out.exists());
}

/// Whether a Slurm cluster answers here; without one the test is skipped visibly (or fails
/// under SILO_REQUIRE_SLURM=1).
fn slurm_up(test: &str) -> bool {
    let up = Command::new("scontrol")
        .arg("ping")
        .output()
        .is_ok_and(|o| o.status.success() && String::from_utf8_lossy(&o.stdout).contains("UP"));
    if !up {
        assert!(
            std::env::var("SILO_REQUIRE_SLURM").as_deref() != Ok("1"),
            "{test}: SILO_REQUIRE_SLURM=1 but no Slurm cluster answers `scontrol ping` \
             (scripts/slurm-local.sh up)"
        );
        eprintln!("SKIPPED {test}: no Slurm cluster here (scripts/slurm-local.sh up starts one)");
    }
    up
}

/// One Slurm test at a time (the cluster has two CPUs).
static SLURM: Mutex<()> = Mutex::new(());

/// The job ids of a submission record.
fn jobs(root: &Path) -> Vec<String> {
    let rec: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("submit.json")).unwrap()).unwrap();
    let mut ids = Vec::new();
    for sub in rec["submissions"].as_array().unwrap() {
        ids.push(sub["array_job"].as_str().unwrap().to_string());
        if let Some(c) = sub["collect_job"].as_str() {
            ids.push(c.to_string());
        }
    }
    ids
}

/// Waits until none of `ids` is queued or running; fails at once on a dependency that can
/// never be satisfied.
fn wait_for(ids: &[String]) {
    let t0 = Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["-h", "-o", "%i %T %r", "-j", &ids.join(",")])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            !text.contains("DependencyNeverSatisfied"),
            "a job waits forever:\n{text}"
        );
        if text.trim().is_empty() {
            return;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "jobs still queued after 300 s:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// The whole path on a real Slurm: a 4-point sweep submitted as an array of 2 at a time, the
/// merge job after it; the merged tables equal a local `silo run` byte for byte, and the
/// record names the jobs.
#[test]
fn submitted_sweep_equals_a_local_run() {
    if !slurm_up("submitted_sweep_equals_a_local_run") {
        return;
    }
    let _one = SLURM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tmp("slurm");
    let f = d.join("s.silo");
    std::fs::write(&f, SWEPT).unwrap();
    let out = d.join("out");
    let (code, stdout, err) = silo(&[
        "submit",
        s(&f),
        "--slurm",
        "--out",
        s(&out),
        "--max-parallel",
        "2",
    ]);
    assert_eq!(code, 0, "{err}");
    let root = out.join("swept");
    assert_eq!(stdout.trim(), s(&root));
    assert!(
        err.contains("4 tasks") && err.contains("2 at a time"),
        "{err}"
    );
    let ids = jobs(&root);
    assert_eq!(ids.len(), 2, "an array and a merge job: {ids:?}");
    wait_for(&ids);
    let (code, status, _) = silo(&["status", s(&root)]);
    assert_eq!(code, 0, "{status}");
    assert!(status.contains("4 completed"), "{status}");
    assert!(
        status.contains("COMPLETED"),
        "the scheduler's view: {status}"
    );
    assert!(
        root.join("summary.parquet").exists(),
        "the merge job did not run: {:?}",
        std::fs::read_dir(root.join("slurm")).map(|r| r.count())
    );
    assert_same_tables(&root, &[0, 1, 2, 3]);
    // A second submit into the same folder is refused and points at --resume.
    let (code, _, err) = silo(&["submit", s(&f), "--slurm", "--out", s(&out)]);
    assert_eq!(code, 2);
    assert!(err.contains("submit --resume"), "{err}");
    let (code, _, err) = silo(&["submit", "--resume", s(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("nothing to resubmit"), "{err}");
}

/// A point whose task fails (here its folder cannot be made: a file is in the way) is shown
/// failed by `silo status` (exit 1), with the others completed; once the cause is gone,
/// `silo submit --resume` runs only that point, and the sweep equals a local run.
#[test]
fn failed_point_is_reported_and_resubmitted() {
    if !slurm_up("failed_point_is_reported_and_resubmitted") {
        return;
    }
    let _one = SLURM.lock().unwrap_or_else(|e| e.into_inner());
    let d = tmp("slurm-fail");
    let f = d.join("s.silo");
    std::fs::write(&f, SWEPT).unwrap();
    let out = d.join("out");
    let root = out.join("swept");
    std::fs::create_dir_all(&root).unwrap();
    std::fs::write(root.join("point_0002"), "in the way").unwrap();
    let (code, _, err) = silo(&["submit", s(&f), "--slurm", "--out", s(&out)]);
    assert_eq!(code, 0, "{err}");
    wait_for(&jobs(&root));
    let (code, status, _) = silo(&["status", s(&root)]);
    assert_eq!(code, 1, "a point failed: {status}");
    assert!(
        status.contains("3 completed") && status.contains("1 failed"),
        "{status}"
    );
    let line = status
        .lines()
        .find(|l| l.trim_start().starts_with("point    2"))
        .unwrap_or_default();
    assert!(
        line.contains("failed") && line.contains("FAILED"),
        "{status}"
    );
    assert!(status.contains("log: "), "{status}");
    assert_eq!(
        rows(&root.join("summary.parquet")),
        3,
        "collected what was there"
    );
    let (code, json, _) = silo(&["status", s(&root), "--format", "json"]);
    assert_eq!(code, 1);
    let j: serde_json::Value = serde_json::from_str(&json).unwrap();
    assert_eq!(j["counts"]["failed"], 1, "{j}");
    assert_eq!(j["points"][2]["state"], "failed", "{j}");

    std::fs::remove_file(root.join("point_0002")).unwrap();
    let (code, _, err) = silo(&["submit", "--resume", s(&root)]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("1 point as array job"),
        "only point 2 again: {err}"
    );
    wait_for(&jobs(&root));
    let (code, status, _) = silo(&["status", s(&root)]);
    assert_eq!(code, 0, "{status}");
    assert!(status.contains("4 completed"), "{status}");
    assert_same_tables(&root, &[0, 1, 2, 3]);
}

/// Points that fail in the run itself (here a hook throws for the taller columns) are shown
/// failed by `silo status` with the error they recorded (exit 1), `silo collect` merges the
/// others (exit 1), and `silo submit --resume --dry-run` on this plain `silo run` folder would
/// resubmit exactly those points. Needs no Slurm.
#[test]
fn status_reports_failed_points_and_resume_picks_them() {
    let d = tmp("failing");
    let f = d.join("s.silo");
    std::fs::write(
        &f,
        SWEPT.replace(
            "set_base_velocity(-0.5 * (grains / 40.0));",
            "if grains > 50.0 { throw \"deliberate failure\"; } set_base_velocity(-0.5);",
        ),
    )
    .unwrap();
    let out = d.join("out");
    let (code, _, err) = silo(&[
        "run",
        s(&f),
        "--out",
        s(&out),
        "--backend",
        "cpu",
        "--threads",
        "1",
    ]);
    assert_eq!(code, 3, "a hook failed: exit 3 (docs/outputs.md): {err}");
    let root = out.join("swept");
    let (code, status, _) = silo(&["status", s(&out)]);
    assert_eq!(code, 1, "{status}");
    assert!(
        status.contains("2 completed") && status.contains("2 failed"),
        "{status}"
    );
    let failed: Vec<&str> = status.lines().filter(|l| l.contains(" failed ")).collect();
    assert_eq!(failed.len(), 2, "{status}");
    assert!(
        failed.iter().all(|l| l.contains("deliberate failure")),
        "{status}"
    );
    assert!(status.contains("silo run --resume"), "{status}");
    let (code, _, err) = silo(&["collect", s(&root)]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("collected 2 of 4"), "{err}");
    let (code, script, err) = silo(&["submit", "--resume", s(&root), "--dry-run"]);
    assert_eq!(code, 0, "{err}");
    assert!(script.contains("slices=(2 3)"), "{script}");
    assert!(err.contains("2 points in an array of 2 tasks"), "{err}");
    assert!(
        !root.join("submit.json").exists(),
        "a dry run wrote the record"
    );
}
