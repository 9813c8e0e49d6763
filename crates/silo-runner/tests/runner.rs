//! The runner in-process: sweeps, resume, ensembles, typed errors, collect, status and the
//! Slurm scripts, without the binary. Inputs are the files in `tests/fixtures/`.

use silo_runner::collect::collect;
use silo_runner::slurm::{SubmitOutcome, SubmitRequest, submit};
use silo_runner::status::{Counts, PointState, experiment_sweep, status_rows};
use silo_runner::{
    Backend, Collect, Manifest, Quiet, Reporter, RunError, RunOptions, RunStatus, run_experiment,
};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

fn fixture(name: &str) -> PathBuf {
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    // On the GPU machine the test binary runs from the root of a copy of the tree, elsewhere.
    let dir = if built.is_dir() {
        built
    } else {
        Path::new("crates/silo-runner/tests/fixtures").to_path_buf()
    };
    dir.join(name)
}

fn opts(out: &Path) -> RunOptions {
    RunOptions {
        out: Some(out.to_path_buf()),
        backend: Backend::Cpu,
        threads: 1,
        checkpoint_every: 400,
        ..RunOptions::default()
    }
}

/// Every completed point's summary, by point, as JSON (bitwise comparable: f64 round-trips).
fn summaries(root: &Path, n: usize) -> Vec<serde_json::Value> {
    (0..n)
        .map(|k| {
            let m = Manifest::read(&silo_runner::point_dir(root, n, k))
                .unwrap()
                .expect("a manifest");
            assert_eq!(m.status, RunStatus::Completed, "point {k}");
            let mut s = m.summary.expect("a summary");
            s.as_object_mut().unwrap().remove("status");
            s
        })
        .collect()
}

#[test]
fn a_sweep_runs_in_process_and_says_what_it_does() {
    let d = tempfile::tempdir().unwrap();
    let said = Collect::default();
    let o = run_experiment(&fixture("small_sweep.silo"), &opts(d.path()), &said).unwrap();
    assert!(!o.interrupted);
    assert_eq!(o.experiments.len(), 1);
    let e = &o.experiments[0];
    assert_eq!(e.name, "small");
    assert_eq!(e.root, d.path().join("small"));
    assert_eq!(e.points.len(), 2);
    for (k, p) in e.points.iter().enumerate() {
        let s = p.result.as_ref().expect("the point ran");
        assert!(s.status.is_completed(), "{}", s.status);
        assert!(s.base_stress > 0.0 && s.base_stress_samples > 0, "{s:?}");
        assert_eq!(p.dir, e.root.join(format!("point_{k:04}")));
        let m = Manifest::read(&p.dir).unwrap().unwrap();
        assert_eq!(m.status, RunStatus::Completed);
        assert_eq!(m.experiment(), Some("small"));
        assert_eq!(m.backend.as_deref(), Some("cpu"));
        assert!(m.particle_steps_per_second.is_some_and(|r| r > 0.0));
    }
    assert_eq!(
        e.summary.as_ref().unwrap().as_deref(),
        Some(e.root.join("summary.parquet").as_path())
    );
    assert_eq!(o.unfinished().count(), 0);
    let text = said.text();
    assert!(text.contains("small point 1/2 (seed = 1)"), "{text}");
    assert!(text.contains("small point 2/2 (seed = 2)"), "{text}");
    assert!(
        text.contains(&format!("results: {}", e.root.display())),
        "{text}"
    );
    let log = std::fs::read_to_string(e.root.join("run.log")).unwrap();
    assert!(log.contains("small point 2/2"), "{log}");
    assert!(log.contains("sweep summary:"), "{log}");
}

/// Stops every point after a number of progress reports, as a signal would.
struct StopAfter {
    calls: AtomicUsize,
    after: usize,
}

impl Reporter for StopAfter {
    fn say(&self, _line: &str) {}
    fn interrupted(&self) -> bool {
        self.calls.fetch_add(1, Ordering::Relaxed) >= self.after
    }
}

#[test]
fn an_interrupted_sweep_resumes_bitwise() {
    let whole = tempfile::tempdir().unwrap();
    run_experiment(&fixture("small_sweep.silo"), &opts(whole.path()), &Quiet).unwrap();
    let want = summaries(&whole.path().join("small"), 2);

    let d = tempfile::tempdir().unwrap();
    let stop = StopAfter {
        calls: AtomicUsize::new(0),
        after: 3,
    };
    let o = run_experiment(&fixture("small_sweep.silo"), &opts(d.path()), &stop).unwrap();
    assert!(o.interrupted);
    let first = &o.experiments[0].points[0];
    let s = first.result.as_ref().unwrap();
    assert_eq!(s.status, RunStatus::Interrupted);
    assert!(first.dir.join("checkpoint.json").exists());
    let (rows, _) = status_rows(&experiment_sweep(&d.path().join("small")).unwrap().1);
    assert!(matches!(
        rows[0].state,
        PointState::Interrupted {
            checkpoint: true,
            gone: false
        }
    ));
    assert_eq!(rows[1].state, PointState::NotStarted, "the sweep stopped");

    // Resumed by folder: the manifest names the file and the output root.
    let said = Collect::default();
    let again = RunOptions {
        resume: true,
        out: None,
        ..opts(d.path())
    };
    let o = run_experiment(&d.path().join("small"), &again, &said).unwrap();
    assert!(!o.interrupted);
    assert!(
        said.text().contains("resuming from step"),
        "{}",
        said.text()
    );
    assert_eq!(summaries(&d.path().join("small"), 2), want);
    // A completed sweep resumed again runs nothing and says so.
    let said = Collect::default();
    run_experiment(&d.path().join("small"), &again, &said).unwrap();
    assert!(said.text().contains("already completed"), "{}", said.text());
}

#[test]
fn an_ensemble_on_the_cpu_ends_as_the_points_alone() {
    let alone = tempfile::tempdir().unwrap();
    let one = RunOptions {
        ensemble: 1,
        ..opts(alone.path())
    };
    run_experiment(&fixture("small_sweep.silo"), &one, &Quiet).unwrap();
    let together = tempfile::tempdir().unwrap();
    let two = RunOptions {
        ensemble: 2,
        ..opts(together.path())
    };
    let said = Collect::default();
    run_experiment(&fixture("small_sweep.silo"), &two, &said).unwrap();
    assert!(
        said.text().contains("2 points as one ensemble"),
        "{}",
        said.text()
    );
    assert_eq!(
        summaries(&together.path().join("small"), 2),
        summaries(&alone.path().join("small"), 2)
    );
    let m = Manifest::read(&together.path().join("small/point_0001"))
        .unwrap()
        .unwrap();
    assert_eq!(m.ensemble.unwrap()["silos"], 2);
    // The run log says where the ensemble's wall time went.
    let log = std::fs::read_to_string(together.path().join("small/run.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("ensemble of 2 on"))
        .unwrap_or_else(|| panic!("no timing line in {log}"));
    assert!(
        line.contains("stepping ") && line.contains("between batches") && line.contains("advances"),
        "{line}"
    );
}

#[test]
fn what_cannot_run_is_refused_with_a_typed_error_and_no_folder() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let o = opts(&out);
    let err = |file: &Path, o: &RunOptions| run_experiment(file, o, &Quiet).unwrap_err();
    match err(&fixture("broken.silo"), &o) {
        RunError::Check { diagnostics, .. } => {
            assert!(
                diagnostics.iter().any(|d| d.contains("cmm")),
                "{diagnostics:?}"
            )
        }
        e => panic!("{e}"),
    }
    assert!(matches!(
        err(&fixture("library.silo"), &o),
        RunError::Library(_)
    ));
    assert!(matches!(err(&fixture(""), &o), RunError::FolderNotFile(_)));
    let named = RunOptions {
        experiment: Some("third".into()),
        ..o.clone()
    };
    match err(&fixture("two_experiments.silo"), &named) {
        RunError::NoSuchExperiment { names, .. } => assert_eq!(names, "first, second"),
        e => panic!("{e}"),
    }
    let points = RunOptions {
        points: Some("0..5".into()),
        ..o.clone()
    };
    let e = err(&fixture("small_sweep.silo"), &points);
    assert!(matches!(e, RunError::Points { points: 2, .. }), "{e}");
    assert!(e.to_string().contains("has 2 sweep points"), "{e}");
    // GPUs asked of a CPU run: refused, saying why and what to do.
    let gpus = RunOptions {
        gpus: silo_runner::Gpus::Count(2),
        ..o.clone()
    };
    let e = err(&fixture("small_sweep.silo"), &gpus);
    assert!(matches!(e, RunError::Gpus(_)), "{e}");
    assert!(
        e.to_string().contains("--backend cpu") && e.to_string().contains("nothing was run"),
        "{e}"
    );
    assert!(!out.exists(), "a refused run made {}", out.display());
}

/// Several GPUs (here: one card named twice, two ensembles on it at once, as if two devices)
/// give every point the tables one GPU gives it, and the manifests name the device. Needs a
/// GPU: skipped without one, failed under SILO_REQUIRE_CUDA=1.
#[test]
fn several_gpus_give_the_results_of_one() {
    if let Err(why) = silo_cuda::device_available() {
        assert!(
            std::env::var("SILO_REQUIRE_CUDA").as_deref() != Ok("1"),
            "SILO_REQUIRE_CUDA=1 but no GPU: {why}"
        );
        eprintln!("-- skipped: no GPU ({why})");
        return;
    }
    let run = |gpus: silo_runner::Gpus| {
        let d = tempfile::tempdir().unwrap();
        let o = RunOptions {
            backend: Backend::Cuda,
            ensemble: 2,
            gpus,
            sets: vec!["grains.count=[120, 160]".into()],
            ..opts(d.path())
        };
        let said = Collect::default();
        let outcome = run_experiment(&fixture("small_sweep.silo"), &o, &said).unwrap();
        assert!(
            outcome.experiments[0]
                .points
                .iter()
                .all(|p| p.result.is_ok())
        );
        (d, said.text())
    };
    let (one, _) = run(silo_runner::Gpus::Count(1));
    let (two, said) = run(silo_runner::Gpus::List(vec![0, 0]));
    assert!(said.contains("over 2 GPUs"), "{said}");
    assert_eq!(
        summaries(&two.path().join("small"), 4),
        summaries(&one.path().join("small"), 4)
    );
    for k in 0..4 {
        let dir = |d: &tempfile::TempDir| silo_runner::point_dir(&d.path().join("small"), 4, k);
        for t in ["wall_forces.parquet", "forces.parquet"] {
            let (a, b) = (dir(&one).join(t), dir(&two).join(t));
            if a.exists() {
                assert_eq!(
                    std::fs::read(&a).unwrap(),
                    std::fs::read(&b).unwrap(),
                    "{}",
                    b.display()
                );
            }
        }
        let m = Manifest::read(&dir(&two)).unwrap().unwrap();
        let device = m
            .rest
            .get("device")
            .and_then(|d| d.as_str())
            .unwrap_or_default();
        assert!(device.contains("GPU 0"), "{device}");
    }
}

#[test]
fn slices_collect_and_status_agree() {
    let d = tempfile::tempdir().unwrap();
    let root = d.path().join("small");
    let slice = RunOptions {
        points: Some("1".into()),
        ..opts(d.path())
    };
    let o = run_experiment(&fixture("small_sweep.silo"), &slice, &Quiet).unwrap();
    assert_eq!(o.experiments[0].points.len(), 1);
    assert_eq!(
        o.experiments[0].summary.as_ref().unwrap(),
        &None,
        "a slice writes no sweep summary"
    );
    let (_, sw) = experiment_sweep(d.path()).unwrap();
    let (rows, _) = status_rows(&sw);
    assert_eq!(
        Counts::of(&rows),
        Counts {
            completed: 1,
            not_started: 1,
            ..Counts::default()
        }
    );
    let c = collect(&root).unwrap();
    assert_eq!((c.collected, c.points), (1, 2));
    assert_eq!(c.missing, ["point_0000 (not started)"]);
    assert!(!c.complete());
    let rest = RunOptions {
        points: Some("0".into()),
        ..opts(d.path())
    };
    run_experiment(&fixture("small_sweep.silo"), &rest, &Quiet).unwrap();
    let c = collect(&root).unwrap();
    assert!(c.complete(), "{c:?}");
    assert_eq!(c.summary, Some(root.join("summary.parquet")));
}

#[test]
fn a_dry_run_submission_writes_the_slices_and_nothing_else() {
    let d = tempfile::tempdir().unwrap();
    let req = SubmitRequest {
        file: fixture("small_sweep.silo"),
        out: Some(d.path().to_path_buf()),
        points_per_task: Some(1),
        max_parallel: Some(1),
        dry_run: true,
        ..SubmitRequest::default()
    };
    match submit(&req, &Quiet).unwrap() {
        SubmitOutcome::DryRun {
            points,
            tasks,
            array_script,
            collect_script,
            ..
        } => {
            assert_eq!((points, tasks), (2, 2));
            assert!(
                array_script.contains("#SBATCH --array=0-1%1"),
                "{array_script}"
            );
            assert!(array_script.contains("slices=(0 1)"), "{array_script}");
            assert!(array_script.contains("--points \"${slices[$SLURM_ARRAY_TASK_ID]}\" --resume"));
            assert!(collect_script.contains(" collect "), "{collect_script}");
        }
        o => panic!("{o:?}"),
    }
    assert_eq!(
        std::fs::read_dir(d.path()).unwrap().count(),
        0,
        "nothing written"
    );
}

/// Counts what a front end is told.
#[derive(Default)]
struct Counting {
    stages: std::sync::Mutex<Vec<(String, u64, bool)>>,
    progress: AtomicUsize,
    stepped: AtomicUsize,
    sweeps: AtomicUsize,
    done: std::sync::Mutex<Vec<(usize, usize)>>,
}

impl Reporter for Counting {
    fn say(&self, _line: &str) {}
    fn sweep_started(&self, points: usize, particle_steps: u64) {
        assert_eq!(points, 2);
        assert!(particle_steps > 0);
        self.sweeps.fetch_add(1, Ordering::Relaxed);
    }
    fn point_done(&self, _particle_steps: u64, done: usize, points: usize) {
        self.done.lock().unwrap().push((done, points));
    }
    fn stage_started(&self, stage: &str, total: u64, open_ended: bool) {
        self.stages
            .lock()
            .unwrap()
            .push((stage.to_string(), total, open_ended));
    }
    fn stage_progress(&self, _done: u64, time: f64, rate: f64) {
        assert!(time >= 0.0 && rate >= 0.0);
        self.progress.fetch_add(1, Ordering::Relaxed);
    }
    fn point_stepped(&self) {
        self.stepped.fetch_add(1, Ordering::Relaxed);
    }
}

#[test]
fn a_reporter_hears_each_stage_and_point() {
    let d = tempfile::tempdir().unwrap();
    let r = Counting::default();
    run_experiment(&fixture("small_sweep.silo"), &opts(d.path()), &r).unwrap();
    assert_eq!(r.sweeps.load(Ordering::Relaxed), 1);
    assert_eq!(*r.done.lock().unwrap(), [(1, 2), (2, 2)]);
    let stages = r.stages.lock().unwrap().clone();
    let names: Vec<&str> = stages.iter().map(|s| s.0.as_str()).collect();
    assert_eq!(names, ["settle", "lower", "settle", "lower"]);
    // A settle stage is open-ended (it ends on its condition); the lowering has a length.
    assert!(stages[0].2 && !stages[1].2, "{stages:?}");
    assert!(stages[1].1 > 0);
    assert!(r.progress.load(Ordering::Relaxed) >= 4);
    assert_eq!(r.stepped.load(Ordering::Relaxed), 2);
}

#[test]
fn a_point_too_large_for_this_machine_is_refused_before_anything_runs() {
    let d = tempfile::tempdir().unwrap();
    let Some((limit, _)) = silo_runner::memory::memory_limit() else {
        return eprintln!("SKIPPED: no memory limit can be read here");
    };
    // Enough grains to need more than this process may use (800 B a grain, rounded up).
    let n = (limit / silo_plan::RESIDENT_BYTES_PER_GRAIN * 2.0) as u64 + 1;
    let o = RunOptions {
        sets: vec![format!("grains.count=[120, {n}]")],
        ..opts(&d.path().join("out"))
    };
    match run_experiment(&fixture("small_sweep.silo"), &o, &Quiet) {
        Err(RunError::TooLarge(msg)) => {
            assert!(msg.contains(&format!("{n} grains")), "{msg}");
            assert!(msg.contains("nothing was run"), "{msg}");
        }
        other => panic!("{other:?}"),
    }
    assert!(!d.path().join("out").exists());
}
