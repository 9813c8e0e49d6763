//! `silo run` end to end on the CPU: physics read back from Parquet, the documented schema,
//! hooks obeyed, hostile hooks stopped with everything measured so far kept.

use arrow_array::{Array, Float64Array, RecordBatch, StringArray};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use std::path::{Path, PathBuf};
use std::process::Command;

mod common;
use common::tmp;

/// `silo ARGS…`: (exit code, stderr).
fn silo(args: &[&str]) -> (i32, String) {
    let (code, _, err) = common::silo(args);
    (code, err)
}

/// `silo run FILE --out OUT --backend cpu --threads 1 EXTRA…`.
fn run_on_cpu(file: &Path, out: &Path, extra: &[&str]) -> (i32, String) {
    let (f, o) = (file.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["run", f, "--out", o, "--backend", "cpu", "--threads", "1"];
    args.extend_from_slice(extra);
    silo(&args)
}

fn read(path: &Path) -> RecordBatch {
    let f = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let builder = ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
    let schema = builder.schema().clone();
    let batches: Vec<RecordBatch> = builder
        .with_batch_size(1 << 24)
        .build()
        .unwrap()
        .map(|b| b.unwrap())
        .collect();
    match batches.len() {
        0 => RecordBatch::new_empty(schema), // a table with no rows still has its schema
        1 => batches[0].clone(),
        n => panic!(
            "{}: {n} batches; small tables are one batch",
            path.display()
        ),
    }
}

fn col<'a>(b: &'a RecordBatch, name: &str) -> &'a Float64Array {
    b.column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_any()
        .downcast_ref::<Float64Array>()
        .unwrap()
}

/// Without friction a static column rests on its base: the mean base force over the last
/// stage equals Σm·g within 0.5 % (read back from forces.parquet and summary.parquet).
#[test]
fn frictionless_column_weighs_on_the_base() {
    let d = tmp("frictionless");
    let f = d.join("f.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
experiment frictionless {
  grains { count = 150; friction = 0 }
  stage fill { lattice = hex; spacing = 1.02 * max_diameter; speed = 1 cm/s }
  stage settle { until kinetic_energy < 1e-9 J or time > 1.5 s }
  stage hold : custom { duration = 0.02 s; probe wall_forces every 1000 steps }
}
"#,
    )
    .unwrap();
    let (code, err) = run_on_cpu(&f, &d, &[]);
    assert_eq!(code, 0, "{err}");
    let forces = read(&d.join("frictionless/forces.parquet"));
    let base = col(&forces, "base_normal");
    let mean = (0..base.len()).map(|i| base.value(i)).sum::<f64>() / base.len() as f64;
    let summary = read(&d.join("frictionless/summary.parquet"));
    let weight = col(&summary, "mass").value(0) * 981.0;
    assert!(
        (mean / weight - 1.0).abs() < 0.005,
        "base {mean} dyn vs weight {weight} dyn"
    );
    let lt = col(&forces, "left_tangential");
    assert!((0..lt.len()).all(|i| lt.value(i).abs() < 1e-3 * weight));
}

/// The quickstart writes every documented table with the documented columns and units.
#[test]
fn quickstart_tables_have_the_documented_schema() {
    let d = tmp("quickstart");
    let (code, err) = silo(&[
        "run",
        "examples/quickstart.silo",
        "--out",
        d.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert_eq!(code, 0, "{err}");
    let dir = d.join("quickstart");
    // run.log: the invocation, the stages, the timing and the summary the terminal showed.
    let log = std::fs::read_to_string(dir.join("run.log")).unwrap();
    let summary = err.lines().find(|l| l.contains("σ_zz(base)")).unwrap();
    for want in [
        "== silo ",
        "examples/quickstart.silo",
        "stage `settle` running",
        "stage `lower` running",
        "particle-steps/s",
        summary,
        "results: ",
    ] {
        assert!(log.contains(want), "run.log lacks `{want}`:\n{log}");
    }
    let expect: &[(&str, &[(&str, &str)])] = &[
        (
            "forces",
            &[
                ("step", ""),
                ("time", "s"),
                ("stage", ""),
                ("base_normal", "dyn"),
                ("base_tangential", "dyn"),
                ("left_normal", "dyn"),
                ("left_tangential", "dyn"),
                ("right_normal", "dyn"),
                ("right_tangential", "dyn"),
                ("kinetic_energy", "erg"),
                ("base_z", "cm"),
                ("column_height", "cm"),
            ],
        ),
        (
            "stress_field",
            &[
                ("stage", ""),
                ("i", ""),
                ("j", ""),
                ("x", "cm"),
                ("z", "cm"),
                ("sxx", "dyn/cm"),
                ("sxz", "dyn/cm"),
                ("szx", "dyn/cm"),
                ("szz", "dyn/cm"),
                ("samples", ""),
            ],
        ),
        (
            "wall_profile",
            &[
                ("stage", ""),
                ("wall", ""),
                ("bin", ""),
                ("z_low", "cm"),
                ("z_high", "cm"),
                ("normal_stress", "dyn/cm"),
                ("tangential_stress", "dyn/cm"),
                ("samples", ""),
            ],
        ),
        (
            "wall_forces",
            &[
                ("step", ""),
                ("stage", ""),
                ("wall", ""),
                ("position", "cm"),
                ("normal", "dyn"),
                ("tangential", "dyn"),
            ],
        ),
        (
            "order",
            &[
                ("step", ""),
                ("stage", ""),
                ("psi6_global", ""),
                ("psi6_local", ""),
                ("contacts", ""),
            ],
        ),
        (
            "events",
            &[("step", ""), ("stage", ""), ("name", ""), ("value", "")],
        ),
        (
            "summary",
            &[
                ("experiment", ""),
                ("grains", ""),
                ("base_stress", "dyn/cm"),
                ("base_stress_stderr", "dyn/cm"),
                ("base_stress_n_eff", ""),
                ("column_height", "cm"),
                ("bulk_density", "g/cm^2"),
                ("psi6", ""),
                ("mass", "g"),
                ("status", ""),
            ],
        ),
    ];
    for (table, cols) in expect {
        let b = read(&dir.join(format!("{table}.parquet")));
        let schema = b.schema();
        for (name, unit) in cols.iter() {
            let f = schema
                .field_with_name(name)
                .unwrap_or_else(|_| panic!("{table} lacks {name}"));
            assert_eq!(
                f.metadata().get("unit").map(String::as_str).unwrap_or(""),
                *unit,
                "{table}.{name}"
            );
        }
    }
    assert!(read(&dir.join("forces.parquet")).num_rows() > 100);
    assert!(read(&dir.join("stress_field.parquet")).num_rows() >= 20);
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["status"], "completed");
    for k in [
        "plan",
        "seed",
        "silo_version",
        "backend",
        "device",
        "start_unix_s",
        "end_unix_s",
        "wall_time_s",
        "particle_steps_per_second",
        "summary",
    ] {
        assert!(m.get(k).is_some(), "manifest lacks {k}");
    }
}

const HOOKED: &str = r#"import "std/paper2018.silo"
experiment hooked {
  grains { count = 60 }
  stage settle { until time > 0.05 s }
  stage lower : custom {
    duration = 0.02 s
    probe wall_forces every 100 steps
    probe snapshot every 10000 steps
    hook on_stage_start = rhai { set_base_velocity(-1.0); record("pushed", 1.0); }
  }
  HOSTILE
}
"#;

/// A hook that sets the base velocity is obeyed: during the stage the base sinks at 1 cm/s.
#[test]
fn hook_sets_the_base_velocity() {
    let d = tmp("hook");
    let f = d.join("h.silo");
    std::fs::write(&f, HOOKED.replace("HOSTILE", "")).unwrap();
    let (code, err) = run_on_cpu(&f, &d, &[]);
    assert_eq!(code, 0, "{err}");
    let forces = read(&d.join("hooked/forces.parquet"));
    let (t, z) = (col(&forces, "time"), col(&forces, "base_z"));
    let n = t.len();
    let slope = (z.value(n - 1) - z.value(0)) / (t.value(n - 1) - t.value(0));
    assert!((slope + 1.0).abs() < 1e-9, "base moved at {slope} cm/s");
    let events = read(&d.join("hooked/events.parquet"));
    let names = events
        .column_by_name("name")
        .unwrap()
        .as_any()
        .downcast_ref::<StringArray>()
        .unwrap();
    assert_eq!(names.value(0), "pushed");
    // Snapshots in LAMMPS dump format, one line per grain.
    let mut dumps: Vec<_> = std::fs::read_dir(d.join("hooked/snapshots"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    dumps.sort();
    assert_eq!(dumps.len(), 3, "{dumps:?}");
    let text = std::fs::read_to_string(&dumps[0]).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "ITEM: TIME");
    assert!(
        lines[1].parse::<f64>().is_ok_and(|t| t > 0.0),
        "{}",
        lines[1]
    );
    assert_eq!(lines[2], "ITEM: TIMESTEP");
    assert_eq!(lines[5], "60");
    assert_eq!(
        lines[10],
        "ITEM: ATOMS id radius x y z vx vy vz fx fy fz type mass omegaz"
    );
    assert_eq!(lines.len(), 11 + 60);
    for l in &lines[11..] {
        let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 14, "{l}");
        // type 1, a positive mass, a finite angular velocity.
        assert_eq!(v[11], 1.0, "{l}");
        assert!(v[12] > 0.0 && v[13].is_finite(), "{l}");
    }
}

/// An endless loop and an unbounded string are stopped by the sandbox, the error names the
/// hook's .silo line, and the tables written so far stay readable.
#[test]
fn hostile_hooks_are_stopped() {
    for (name, code_text, expect) in [
        (
            "loop",
            "hook on_sample every 200 steps in lower = rhai { let i = 0; loop { i += 1; } }",
            "operations",
        ),
        (
            "string",
            "hook on_sample every 200 steps in lower = rhai { let s = \"xx\"; loop { s += s; } }",
            "string",
        ),
    ] {
        let d = tmp(name);
        let f = d.join("h.silo");
        std::fs::write(&f, HOOKED.replace("HOSTILE", code_text)).unwrap();
        let (code, err) = run_on_cpu(&f, &d, &[]);
        assert_eq!(code, 3, "{name}: a hook failed, exit 3: {err}");
        assert!(err.to_lowercase().contains(expect), "{name}: {err}");
        let line = HOOKED.lines().position(|l| l.contains("HOSTILE")).unwrap() + 1;
        assert!(
            err.contains(&format!("h.silo:{line}")),
            "{name}: the error should name the hook's line {line}: {err}"
        );
        let forces = read(&d.join("hooked/forces.parquet"));
        assert!(
            forces.num_rows() >= 1,
            "{name}: measurements before the failure are kept"
        );
        let m: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("hooked/manifest.json")).unwrap())
                .unwrap();
        assert!(
            m["status"].as_str().unwrap().starts_with("failed"),
            "{name}: {}",
            m["status"]
        );
        assert_eq!(m["summary"]["failure"], "hook", "{name}: {m}");
    }
}

/// A run killed with SIGKILL leaves only complete, readable files; `silo run --resume`
/// continues from its last checkpoint and ends with bitwise the state, and the same force
/// table, as a run that was never interrupted.
#[test]
fn killed_run_resumes_bitwise() {
    stop_and_resume("kill", None);
}

/// SIGTERM (Slurm, systemd, `timeout`) stops a run as Ctrl-C does: the batch finishes, every
/// table and the summary are written, the manifest says `interrupted`, a checkpoint is saved
/// where it stopped, the exit code is 143 — and `--resume` ends bitwise as an uninterrupted run.
#[test]
fn sigterm_stops_cleanly_and_resumes_bitwise() {
    stop_and_resume("term", Some("-TERM"));
}

/// Runs a small experiment once cleanly and once stopped by `signal` (None: SIGKILL) as soon
/// as its first checkpoint exists, then resumes the stopped one and compares.
fn stop_and_resume(name: &str, signal: Option<&str>) {
    let d = tmp(name);
    let f = d.join("k.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
experiment killme {
  grains { count = 200 }
  stage settle { until time > 0.3 s }
  stage lower { base_velocity = -1 cm/s; duration = 0.05 s; probe wall_forces every 500 steps }
}
"#,
    )
    .unwrap();
    let args = |out: &Path| -> Vec<String> {
        [
            "run",
            f.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--backend",
            "cpu",
            "--threads",
            "2",
            "--checkpoint-every",
            "15000",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect()
    };
    let clean = d.join("clean");
    let (code, err) = silo(&args(&clean).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");

    let killed = d.join("killed");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let mut child = Command::new(env!("CARGO_BIN_EXE_silo"))
        .args(args(&killed))
        .current_dir(root)
        .env("CI", "1")
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let ckpt = killed.join("killme/checkpoint.json");
    let t0 = std::time::Instant::now();
    // The first periodic checkpoint (step 15 000), not the one at the settle stage's start.
    let periodic = || {
        std::fs::read(&ckpt)
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .and_then(|j| j["snapshot"]["step"].as_u64())
            .is_some_and(|s| s >= 15_000)
    };
    while !periodic() {
        assert!(t0.elapsed().as_secs() < 120, "no checkpoint appeared");
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be stopped"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let manifest = killed.join("killme/manifest.json");
    match signal {
        None => {
            child.kill().unwrap(); // SIGKILL, as soon as a first checkpoint exists
            child.wait().unwrap();
        }
        Some(sig) => {
            let pid = child.id().to_string();
            let ok = Command::new("kill").args([sig, &pid]).status().unwrap();
            assert!(ok.success());
            let out = child.wait_with_output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(143), "{err}");
            assert!(err.contains("interrupted (SIGTERM)"), "{err}");
            let m: serde_json::Value =
                serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
            assert_eq!(m["status"], "interrupted", "{m}");
            assert_eq!(m["summary"]["status"], "interrupted", "{m}");
            assert!(m["summary"]["steps"].as_u64().unwrap() > 15_000, "{m}");
            let ck: serde_json::Value =
                serde_json::from_slice(&std::fs::read(&ckpt).unwrap()).unwrap();
            assert_eq!(
                ck["snapshot"]["step"], m["summary"]["steps"],
                "the checkpoint is not where the run stopped"
            );
        }
    }
    let ck: serde_json::Value = serde_json::from_slice(&std::fs::read(&ckpt).unwrap()).unwrap();
    assert!(
        ck["state"]["stage"].as_u64().unwrap() < 3,
        "stopped after it finished: the test proves nothing"
    );
    for e in std::fs::read_dir(killed.join("killme")).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "parquet") {
            read(&p); // every table left behind is complete
        }
        assert!(
            !p.file_name().unwrap().to_string_lossy().contains(".tmp"),
            "a temporary file was left"
        );
    }

    // `silo run --resume DIR` finds the .silo file and output root in DIR's manifest.
    let dir = killed.join("killme").to_string_lossy().into_owned();
    let a: Vec<String> = [
        "run",
        "--resume",
        dir.as_str(),
        "--backend",
        "cpu",
        "--threads",
        "2",
        "--checkpoint-every",
        "15000",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let (code, err) = silo(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("resuming from step"), "{err}");
    let load = |dir: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.join("killme/checkpoint.json")).unwrap()).unwrap()
    };
    let (x, y) = (load(&clean), load(&killed));
    assert_eq!(x["state"], y["state"]);
    assert!(
        x["snapshot"] == y["snapshot"],
        "the resumed run ended in another state"
    );
    let (fx, fy) = (
        read(&clean.join("killme/forces.parquet")),
        read(&killed.join("killme/forces.parquet")),
    );
    assert_eq!(fx.num_rows(), fy.num_rows());
    let (bx, by) = (col(&fx, "base_normal"), col(&fy, "base_normal"));
    assert!((0..bx.len()).all(|i| bx.value(i) == by.value(i)));
    // A finished point is not run again.
    let (code, err) = silo(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("already completed"), "{err}");
}

const SWEPT: &str = r#"import "std/paper2018.silo"
experiment swept {
  grains { count = 40 }
  stage settle { until time > 0.02 s }
  stage lower : custom {
    duration = 0.01 s
    probe wall_forces every 100 steps
    probe stress_field cells_across = 5 every 2000 steps
    probe wall_profile bin = 1 cm every 2000 steps
    hook on_stage_start = rhai { set_base_velocity(-0.5 * (grains / 40.0)); }
  }
  sweep { grains.count = [40, 60]; seed = [1, 2] }
}
"#;

/// A sweep run as one ensemble (`--ensemble 4`: the four points step in lockstep, each with
/// its own hook-driven base) writes the same tables, byte for byte, as the points run one at
/// a time, and its manifests say they ran as an ensemble.
#[test]
fn ensemble_sweep_writes_the_same_tables() {
    let d = tmp("ensemble");
    let f = d.join("s.silo");
    std::fs::write(&f, SWEPT).unwrap();
    let mut outs = Vec::new();
    for k in ["1", "4"] {
        let out = d.join(format!("e{k}"));
        let (code, err) = run_on_cpu(&f, &out, &["--ensemble", k]);
        assert_eq!(code, 0, "{err}");
        if k == "4" {
            assert!(err.contains("4 points as one ensemble"), "{err}");
        }
        outs.push(out.join("swept"));
    }
    for p in 0..4 {
        let point = format!("point_{p:04}");
        for t in ["forces", "stress_field", "wall_profile", "summary"] {
            let file = format!("{point}/{t}.parquet");
            let (a, b) = (
                std::fs::read(outs[0].join(&file)).unwrap(),
                std::fs::read(outs[1].join(&file)).unwrap(),
            );
            assert!(a == b, "{file} differs between --ensemble 1 and 4");
        }
        let m: serde_json::Value = serde_json::from_slice(
            &std::fs::read(outs[1].join(format!("{point}/manifest.json"))).unwrap(),
        )
        .unwrap();
        assert_eq!(m["ensemble"]["silos"], 4, "{m}");
    }
    let forces = read(&outs[1].join("point_0003/forces.parquet"));
    assert!(forces.num_rows() > 10);
}

/// One writer per folder: a second run into the `--out` of a running one is refused with a
/// message naming the holder, and writes nothing; a lock file left behind by a dead process
/// is taken over with a note. Points of one sweep run side by side with `--point`.
#[test]
fn second_writer_is_refused() {
    let d = tmp("lock");
    let f = d.join("l.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
experiment locked {
  grains { count = 100 }
  stage settle { until time > 2 s }
  sweep { seed = [1, 2] }
}
"#,
    )
    .unwrap();
    let out = d.join("out");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let cmd = |extra: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_silo"));
        c.args(["run", f.to_str().unwrap(), "--out", out.to_str().unwrap()])
            .args(["--backend", "cpu", "--threads", "1"])
            .args(extra)
            .current_dir(root)
            .env("CI", "1");
        c
    };
    let mut first = cmd(&[])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let manifest = out.join("locked/point_0000/manifest.json");
    let t0 = std::time::Instant::now();
    while !manifest.exists() {
        assert!(t0.elapsed().as_secs() < 60, "the first run did not start");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    for extra in [&[][..], &["--point", "1"][..]] {
        let second = cmd(extra).output().unwrap();
        let err = String::from_utf8_lossy(&second.stderr);
        assert_eq!(second.status.code(), Some(2), "{extra:?}: {err}");
        assert!(
            err.contains("is being written by another silo run (pid")
                && err.contains(&first.id().to_string()),
            "{err}"
        );
    }
    assert!(
        !out.join("locked/point_0001").exists(),
        "the refused run wrote a point folder"
    );
    first.kill().unwrap();
    first.wait().unwrap();

    // The SIGKILLed run left its record; the kernel released its lock.
    let lock = out.join("locked/.silo-lock");
    assert!(std::fs::read_to_string(&lock).unwrap().contains("pid"));
    let short = [
        "--set",
        "stage.settle.until=time > 0.01 s",
        "--set",
        "stage.lower.duration=0.01 s",
    ];
    let third = cmd(&short).output().unwrap();
    let err = String::from_utf8_lossy(&third.stderr);
    assert_eq!(third.status.code(), Some(0), "{err}");
    assert!(err.contains("no longer holds it"), "{err}");
    assert_eq!(
        std::fs::read_to_string(&lock).unwrap(),
        "",
        "record not cleared"
    );
}

/// `--resume DIR` identifies a plan by its content: a run with a hook, started with a relative
/// path, resumes from another directory (the hook's `file:line` origin differs, its code does
/// not). A checkpoint whose counters are impossible is refused with the field named.
#[test]
fn resume_from_anywhere_and_refuse_impossible_checkpoints() {
    let d = tmp("anywhere");
    std::fs::write(
        d.join("h.silo"),
        r#"import "std/paper2018.silo"
experiment hooked {
  grains { count = 100 }
  stage settle { until time > 0.4 s }
  stage lower { base_velocity = -1 cm/s; duration = 0.01 s; probe wall_forces every 500 steps }
  hook on_sample every 1000 steps = rhai { let e = kinetic_energy; }
}
"#,
    )
    .unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_silo"))
        .args(["run", "h.silo", "--out", "out", "--backend", "cpu"])
        .args(["--threads", "1", "--checkpoint-every", "20000"])
        .current_dir(&d)
        .env("CI", "1")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let dir = d.join("out/hooked");
    let ckpt = dir.join("checkpoint.json");
    let t0 = std::time::Instant::now();
    while !ckpt.exists() {
        assert!(t0.elapsed().as_secs() < 60, "no checkpoint appeared");
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    assert_eq!(child.wait().unwrap().code(), Some(143));

    // Damaged, it is refused, naming the field (the manifest leads --resume to this folder).
    let good = std::fs::read(&ckpt).unwrap();
    let mut j: serde_json::Value = serde_json::from_slice(&good).unwrap();
    j["state"]["done"] = serde_json::json!(u64::MAX);
    std::fs::write(&ckpt, j.to_string()).unwrap();
    let abs = dir.to_string_lossy().into_owned();
    let (code, err) = silo(&["run", "--resume", &abs, "--backend", "cpu"]);
    assert_ne!(code, 0, "{err}");
    assert!(err.contains("state.done"), "{err}");
    std::fs::write(&ckpt, good).unwrap();

    // Intact, it resumes from another directory, by absolute path.
    let (code, err) = silo(&[
        "run",
        "--resume",
        &abs,
        "--backend",
        "cpu",
        "--threads",
        "1",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("resuming from step"), "{err}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["status"], "completed", "{m}");
}

/// A full disk fails the run honestly: the error names the file and the bytes it needed, the
/// manifest says `failed` with the reason, no temporary is left, and every file there is
/// complete. Needs a small tmpfs (root); skipped, visibly, where it cannot be mounted.
#[test]
fn full_disk_fails_honestly() {
    let d = tmp("full");
    let disk = d.join("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=160k", "tmpfs"])
        .arg(&disk)
        .stderr(std::process::Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !mounted {
        // SILO_REQUIRE_TMPFS=1 (set by .ci/run): a skip is a failure.
        assert!(
            !std::env::var("SILO_REQUIRE_TMPFS").is_ok_and(|v| v == "1"),
            "SILO_REQUIRE_TMPFS=1, but a small tmpfs cannot be mounted here (needs root)"
        );
        eprintln!("-- skipped: cannot mount a small tmpfs here (needs root)");
        return;
    }
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(&self.0).status();
        }
    }
    let _guard = Unmount(disk.clone());
    let f = d.join("full.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
experiment full {
  grains { count = 100 }
  stage settle { until time > 0.05 s; probe wall_force_distribution every 10 steps }
  stage lower { base_velocity = -1 cm/s; duration = 0.001 s }
}
"#,
    )
    .unwrap();
    let (code, err) = run_on_cpu(&f, &disk, &[]);
    assert_eq!(code, 4, "an output could not be written: exit 4: {err}");
    let dir = disk.join("full");
    assert!(
        err.contains("No space left on device")
            && err.contains(&dir.display().to_string())
            && err.contains("bytes)"),
        "{err}"
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("manifest.json")).unwrap()).unwrap();
    let status = m["status"].as_str().unwrap();
    assert!(
        status.starts_with("failed") && status.contains("No space left"),
        "{status}"
    );
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(!name.contains(".tmp"), "temporary {name} left behind");
        if name.ends_with(".parquet") {
            read(&p);
        }
    }
}

/// A hook that logs every step prints its first lines, then at most one a second, and says
/// how many it dropped; `--threads` above the core count warns and is capped.
#[test]
fn hook_logs_are_rate_limited_and_threads_capped() {
    let d = tmp("loud");
    let f = d.join("loud.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
experiment loud {
  grains { count = 30 }
  stage settle { until time > 0.003 s }
  stage lower { base_velocity = -1 cm/s; duration = 0.0001 s }
  hook on_sample every 1 steps in settle = rhai { log("step " + step); }
}
"#,
    )
    .unwrap();
    let (o, file) = (d.join("out"), f.to_string_lossy().into_owned());
    let o = o.to_string_lossy().into_owned();
    let (code, err) = silo(&[
        "run",
        &file,
        "--out",
        &o,
        "--backend",
        "cpu",
        "--threads",
        "100000",
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("warning: --threads 100000 is more than"),
        "{err}"
    );
    let shown = err.lines().filter(|l| l.contains("hook: step")).count();
    assert!((50..60).contains(&shown), "{shown} lines shown:\n{err}");
    assert!(err.contains("log lines not shown"), "{err}");
}

/// A grain too fast for the skin because a hook drives the base too fast is blamed on that
/// hook (its line named), not on dt.
#[test]
fn too_fast_base_names_the_hook() {
    let d = tmp("fastbase");
    let f = d.join("fast.silo");
    let text = r#"import "std/paper2018.silo"
experiment fast {
  grains { count = 60 }
  stage settle { until time > 0.05 s }
  stage lower : custom { duration = 0.01 s }
  hook on_stage_start in lower = rhai { set_base_velocity(VELOCITY); }
}
"#;
    for v in ["1e5", "9e4"] {
        std::fs::write(&f, text.replace("VELOCITY", v)).unwrap();
        let (code, err) = run_on_cpu(&f, &d.join(format!("out{v}")), &[]);
        assert_eq!(
            code, 3,
            "{v}: the hook drove the base too fast: exit 3: {err}"
        );
        assert!(
            err.contains("as set by the hook at") && err.contains("fast.silo:6"),
            "{v}: {err}"
        );
        assert!(!err.contains("reduce dt"), "{v}: {err}");
    }
}

/// A run that fails keeps its last good state as `checkpoint.json` (at the latest, the start of
/// the failing stage) and writes the state the error left, with the error, to `failure.json`.
#[test]
fn failed_run_keeps_its_last_good_state() {
    let d = tmp("failstate");
    let f = d.join("fail.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
experiment failing {
  grains { count = 40 }
  stage settle { until time > 0.01 s }
  stage lower : custom { duration = 0.01 s }
  hook on_sample every 500 steps in lower = rhai { if time > 0.015 { throw "boom"; } }
}
"#,
    )
    .unwrap();
    let (code, err) = run_on_cpu(&f, &d.join("out"), &[]);
    assert_eq!(code, 3, "{err}");
    assert!(err.contains("boom"), "{err}");
    let dir = d.join("out/failing");
    let load = |name: &str| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(dir.join(name)).unwrap()).unwrap()
    };
    let (ck, fail) = (load("checkpoint.json"), load("failure.json"));
    assert!(fail["error"].as_str().unwrap().contains("boom"), "{fail}");
    let good = ck["snapshot"]["step"].as_u64().unwrap();
    let bad = fail["step"].as_u64().unwrap();
    assert_eq!(
        ck["state"]["stage"], 2,
        "the last good state is in the failing stage"
    );
    assert!(good < bad, "last good step {good}, failure at {bad}");
    assert_eq!(fail["last_good_checkpoint_step"].as_u64(), Some(good));
    assert!(fail["snapshot"]["grains"]["x"].as_array().unwrap().len() == 40);
}

/// Sweep tables are tidy: every point's tables end with one typed column per sweep axis
/// (named as the summary's columns, `friction` and `seed`, or a `let`'s own name), the sweep
/// summary has the same
/// columns, and the pandas, polars and DuckDB examples of docs/outputs.md run on them.
#[test]
fn sweep_tables_carry_typed_axis_columns() {
    use arrow_array::UInt64Array;
    let d = tmp("tidy");
    let f = d.join("s.silo");
    std::fs::write(
        &f,
        r#"import "std/paper2018.silo"
let speed = 0.5 cm/s
experiment swept {
  grains { count = 40 }
  stage settle { until time > 0.02 s }
  stage lower {
    base_velocity = -speed
    duration = 0.01 s
    probe wall_forces every 100 steps
    probe wall_profile bin = 1 cm every 2000 steps
  }
  sweep { grains.friction = [0.2, 0.4]; seed = [1, 2]; speed = [0.5 cm/s] }
}
"#,
    )
    .unwrap();
    let out = d.join("out");
    let (code, err) = run_on_cpu(&f, &out, &[]);
    assert_eq!(code, 0, "{err}");
    let root = out.join("swept");
    let names = |b: &RecordBatch| -> Vec<String> {
        b.schema()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .collect()
    };
    let axes = ["friction", "seed", "speed"];
    for (p, (mu, seed)) in [(0.2, 1), (0.2, 2), (0.4, 1), (0.4, 2)]
        .into_iter()
        .enumerate()
    {
        let dir = root.join(format!("point_{p:04}"));
        for t in [
            "forces",
            "wall_profile",
            "stress_field",
            "wall_forces",
            "order",
            "events",
        ] {
            let b = read(&dir.join(format!("{t}.parquet")));
            let n = names(&b);
            assert_eq!(&n[n.len() - 3..], axes, "{t}.parquet ends with the axes");
        }
        let b = read(&dir.join("forces.parquet"));
        assert!(b.num_rows() > 10);
        assert!(col(&b, "friction").values().iter().all(|&v| v == mu));
        let s = b.column_by_name("seed").unwrap();
        let s = s
            .as_any()
            .downcast_ref::<UInt64Array>()
            .expect("seed is UInt64, as in the summary");
        assert!(s.values().iter().all(|&v| v == seed));
        let field = b.schema().field_with_name("speed").unwrap().clone();
        assert_eq!(
            field.metadata().get("unit").map(String::as_str),
            Some("cm/s")
        );
        assert!(col(&b, "speed").values().iter().all(|&v| v == 0.5));
    }
    let s = read(&root.join("summary.parquet"));
    assert_eq!(s.num_rows(), 4);
    let n = names(&s);
    assert_eq!(
        n.last().map(String::as_str),
        Some("speed"),
        "the axis it has no column of"
    );
    assert_eq!(col(&s, "friction").values(), &[0.2, 0.2, 0.4, 0.4]);

    // The documented dataframe examples, run as written (their `results = …` line pointed here).
    let have = Command::new("python3")
        .args(["-c", "import pandas, polars, duckdb"])
        .status()
        .is_ok_and(|s| s.success());
    if !have {
        assert!(
            std::env::var("SILO_REQUIRE_PYDATA").as_deref() != Ok("1"),
            "SILO_REQUIRE_PYDATA=1 but pandas, polars or duckdb cannot be imported"
        );
        eprintln!(
            "SKIPPED: the docs' pandas/polars/DuckDB examples (pip install pandas polars duckdb pyarrow)"
        );
        return;
    }
    let doc = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/outputs.md"
    ))
    .unwrap();
    let section = &doc[doc.find("## Sweep axes").unwrap()..];
    let section = &section[..3 + section[3..].find("\n## ").unwrap()];
    let blocks: Vec<&str> = section
        .split("```python\n")
        .skip(1)
        .map(|b| &b[..b.find("```").unwrap()])
        .collect();
    assert_eq!(blocks.len(), 3, "pandas, polars, DuckDB");
    for b in blocks {
        let code = b.replacen(
            "results = \"results/swept\"",
            &format!("results = {:?}", root.to_str().unwrap()),
            1,
        );
        assert!(
            code != b,
            "each example starts from `results = \"results/swept\"`"
        );
        let o = Command::new("python3")
            .args(["-c", &code])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "{code}\n{text}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            text.contains("0.2") && text.contains("0.4"),
            "{code}\n{text}"
        );
    }
}

/// A run with no `wall_forces` sample has no time mean of σ_zz: the terminal says n/a, and the
/// manifest and `summary.parquet` hold null for it and its error, never the instantaneous value
/// dressed as a mean.
#[test]
fn no_samples_means_null_not_a_number() {
    let d = tmp("nosamples");
    let f = d.join("n.silo");
    std::fs::write(
        &f,
        "import \"std/paper2018.silo\"\nexperiment bare {\n  grains { count = 40 }\n  \
         stage settle { until time > 0.01 s }\n  stage lower : custom { duration = 0.002 s }\n}\n",
    )
    .unwrap();
    let (code, err) = run_on_cpu(&f, &d, &[]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("σ_zz(base) n/a (no wall_forces samples)"),
        "{err}"
    );
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("bare/manifest.json")).unwrap()).unwrap();
    for k in ["base_stress", "base_stress_stderr", "base_stress_n_eff"] {
        assert!(m["summary"][k].is_null(), "{k}: {}", m["summary"]);
    }
    assert_eq!(m["summary"]["base_stress_samples"], 0);
    let s = read(&d.join("bare/summary.parquet"));
    for k in ["base_stress", "base_stress_stderr", "base_stress_n_eff"] {
        assert!(
            s.column_by_name(k).unwrap().is_null(0),
            "{k} in summary.parquet"
        );
    }
    assert!(col(&s, "column_height").value(0) > 0.0);
}
