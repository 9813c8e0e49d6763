//! The `silo` binary: exit codes and output formats of `check` and `plan`.

use std::process::Command;

mod common;
use common::silo;

#[test]
fn check_exit_codes() {
    assert_eq!(silo(&["check", "examples", "stdlib"]).0, 0);
    let (code, _, err) = silo(&["check", "tests/check/fixtures/units.silo"]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("error[E0201]") && err.contains("units.silo:3:18"),
        "{err}"
    );
    assert_eq!(silo(&["check", "tests/check/fixtures/timestep.silo"]).0, 1);
    assert_eq!(silo(&["check", "no/such/file.silo"]).0, 2);
    assert_eq!(silo(&["check", "--format", "yaml", "examples"]).0, 2);
}

#[test]
fn deny_warnings_fails_on_warnings() {
    let f = std::env::temp_dir().join(format!("silo-warn-{}.silo", std::process::id()));
    std::fs::write(
        &f,
        "import \"std/paper2018.silo\"\nexperiment w { grains { count = 10 } let unused = 1 }\n",
    )
    .unwrap();
    let p = f.to_string_lossy().into_owned();
    assert_eq!(silo(&["check", &p]).0, 0);
    assert_eq!(silo(&["check", "--deny-warnings", &p]).0, 1);
    std::fs::remove_file(f).ok();
}

#[test]
fn json_and_github_formats() {
    let (_, out, _) = silo(&[
        "check",
        "--format",
        "json",
        "tests/check/fixtures/units.silo",
    ]);
    let v: serde_json::Value = serde_json::from_str(&out).expect("valid JSON");
    assert_eq!(v["errors"], 5);
    let d = &v["diagnostics"][0];
    assert_eq!(
        (d["code"].as_str(), d["line"].as_u64(), d["column"].as_u64()),
        (Some("E0201"), Some(3), Some(18))
    );
    let (_, out, _) = silo(&[
        "check",
        "--format",
        "github",
        "tests/check/fixtures/units.silo",
    ]);
    assert!(
        out.lines()
            .next()
            .unwrap()
            .starts_with("::error file=tests/check/fixtures/units.silo,line=3,col=18,"),
        "{out}"
    );
}

#[test]
fn plan_prints_cgs_json() {
    let (code, out, err) = silo(&[
        "plan",
        "examples/table1_mu06.silo",
        "--json",
        "--point",
        "17",
    ]);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let e = &v["experiments"][0];
    assert_eq!(e["points"], 320);
    let p = &e["plans"][0];
    assert_eq!(p["grains"]["count"], 400);
    assert_eq!(p["seed"], 2);
    assert_eq!(
        silo(&["plan", "examples/table1_mu06.silo", "--point", "320"]).0,
        2
    );
    assert_eq!(silo(&["plan", "tests/check/fixtures/units.silo"]).0, 1);
}

/// `silo run` refuses what it would run wrongly, before writing anything: an `--experiment`
/// the file lacks (listing those it has) and a library (a file with no `experiment`), even
/// one reached by a path that goes up — nothing is written, inside or outside `--out`.
#[test]
fn run_refuses_unknown_experiments_and_libraries() {
    let d = std::env::temp_dir().join(format!("silo-refuse-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("src")).unwrap();
    let out = d.join("out");
    let o = out.to_str().unwrap();
    let (code, _, err) = silo(&[
        "run",
        "examples/quickstart.silo",
        "--experiment",
        "quikstart",
        "--out",
        o,
        "--backend",
        "cpu",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no experiment `quikstart`") && err.contains("quickstart"),
        "{err}"
    );
    let lib = d.join("src/lib.silo");
    std::fs::write(&lib, "silo { width = 20 cm }\n").unwrap();
    let up = format!("{}/src/../src/lib.silo", d.display());
    for path in [lib.to_str().unwrap(), up.as_str(), "stdlib/paper2018.silo"] {
        let (code, _, err) = silo(&["run", path, "--out", o, "--backend", "cpu"]);
        assert_eq!(code, 2, "{path}: {err}");
        assert!(
            err.contains("no experiment in") && err.contains("did you mean to import it"),
            "{err}"
        );
    }
    assert!(!out.exists(), "a refused run wrote into --out");
    let entries: Vec<_> = std::fs::read_dir(&d).unwrap().collect();
    assert_eq!(entries.len(), 1, "a refused run wrote beside --out");
}

/// `silo plan … | head` and `silo check --format json … | head`: a reader that goes away ends
/// silo quietly (exit 0), never with a panic.
#[test]
fn closed_pipe_ends_quietly() {
    use std::io::Read;
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    for args in [
        &["plan", "examples/table1_mu06.silo"][..],
        &["check", "--format", "json", "tests/check/fixtures"][..],
    ] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_silo"))
            .args(args)
            .current_dir(root)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut first = [0u8; 16];
        child.stdout.take().unwrap().read_exact(&mut first).unwrap(); // then the pipe closes
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(
            matches!(out.status.code(), Some(0) | Some(1)),
            "{args:?}: {:?} {err}",
            out.status
        );
    }
}

/// `--out` naming a file is refused before anything is made, and the file is left as it was.
#[test]
fn out_naming_a_file_is_refused() {
    let f = std::env::temp_dir().join(format!("silo-out-file-{}.txt", std::process::id()));
    std::fs::write(&f, "keep me").unwrap();
    let (code, _, err) = silo(&[
        "run",
        "examples/quickstart.silo",
        "--out",
        f.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("is a file, not a folder"), "{err}");
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "keep me");
    let _ = std::fs::remove_file(&f);
}

/// A point that this machine's memory cannot hold is refused before anything runs (the kernel's
/// OOM killer would end the whole sweep mid-run and leave its folders half written): exit 2,
/// the point, the estimate and the limit named, no folder made.
#[test]
fn a_point_too_large_for_memory_is_refused() {
    // 1e8 grains need ≈ 75 GiB (800 B a grain): refused on any machine with less.
    let meminfo = std::fs::read_to_string("/proc/meminfo").unwrap_or_default();
    let kib = |name: &str| {
        meminfo
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| {
                v.trim_start_matches(':')
                    .trim()
                    .trim_end_matches("kB")
                    .trim()
                    .parse::<f64>()
                    .ok()
            })
    };
    // SILO_REQUIRE_MEMORY_REFUSAL=1 (set by .ci/run): a skip is a failure.
    let required = std::env::var("SILO_REQUIRE_MEMORY_REFUSAL").is_ok_and(|v| v == "1");
    let skip = |why: String| {
        assert!(!required, "SILO_REQUIRE_MEMORY_REFUSAL=1, but {why}");
        eprintln!("SKIPPED: {why}");
    };
    let (Some(mem), swap) = (kib("MemTotal"), kib("SwapTotal").unwrap_or(0.0)) else {
        return skip("no /proc/meminfo here".into());
    };
    if (mem + swap) * 1024.0 > 70e9 {
        return skip(format!(
            "this machine may hold 1e8 grains ({:.0} GiB)",
            (mem + swap) / 1048576.0
        ));
    }
    let d = std::env::temp_dir().join(format!("silo-oom-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let out = d.to_str().unwrap();
    // A sweep names the point; one silo alone is named by its experiment.
    for (set, named) in [
        ("grains.count=[400, 100000000]", "point 1 of `quickstart`"),
        (
            "grains.count=100000000",
            "experiment `quickstart` has 100000000 grains",
        ),
    ] {
        let (code, _, err) = silo(&[
            "run",
            "examples/quickstart.silo",
            "--backend",
            "cpu",
            "--out",
            out,
            "--set",
            set,
        ]);
        assert_eq!(code, 2, "{err}");
        assert!(err.contains(named), "{err}");
        assert!(
            err.contains("100000000 grains") && err.contains("GiB"),
            "{err}"
        );
        assert!(err.contains("nothing was run"), "{err}");
        assert!(!d.exists(), "a refused run made {}", d.display());
    }
}

/// A run whose standard output and error go to a reader that goes away (`silo run … 2>&1 |
/// tee log`, `tee` killed) goes on to the end: exit 0, every table written, the manifest
/// `completed`, and the run log holds the lines that could not be shown.
#[test]
fn run_outlives_a_closed_pipe() {
    use std::io::Read;
    let d = std::env::temp_dir().join(format!("silo-pipe-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    let mut child = Command::new(env!("CARGO_BIN_EXE_silo"))
        .args([
            "run",
            "examples/quickstart.silo",
            "--backend",
            "cpu",
            "--threads",
            "1",
        ])
        .args([
            "--set",
            "grains.count=60",
            "--set",
            "stage.settle.until=time > 0.02 s",
        ])
        .args([
            "--set",
            "stage.lower.duration=0.02 s",
            "--out",
            d.to_str().unwrap(),
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .env("CI", "1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 8];
    child.stderr.take().unwrap().read_exact(&mut first).unwrap(); // then both pipes close
    drop(child.stdout.take());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "{status:?}");
    let run = d.join("quickstart");
    let manifest = std::fs::read_to_string(run.join("manifest.json")).unwrap();
    assert!(manifest.contains("\"completed\""), "{manifest}");
    for t in ["summary.parquet", "forces.parquet", "wall_forces.parquet"] {
        assert!(run.join(t).is_file(), "{t} missing");
    }
    let log = std::fs::read_to_string(run.join("run.log")).unwrap();
    assert!(log.contains("completed"), "{log}");
    let _ = std::fs::remove_dir_all(&d);
}

/// `--backend cuda` where no GPU can be used is refused before anything is made: a clear
/// error, exit 2, no results folder, no `results:` line. (Skipped on a machine with a GPU.)
#[test]
fn cuda_without_a_gpu_is_refused_before_writing() {
    if Command::new("nvidia-smi")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        eprintln!("SKIPPED cuda_without_a_gpu_is_refused_before_writing: this machine has a GPU");
        return;
    }
    let out = std::env::temp_dir().join(format!("silo-nocuda-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let (code, stdout, err) = silo(&[
        "run",
        "examples/quickstart.silo",
        "--backend",
        "cuda",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--backend cuda") && err.contains("--backend cpu"),
        "{err}"
    );
    assert!(!stdout.contains("results:"), "{stdout}");
    assert!(!out.exists(), "{} was made", out.display());
}

/// `silo plan ARGS` at the repository root with the bench cache in `cache`: its stderr (the
/// price) and its stdout (the plans and price as JSON); it must succeed.
fn plan_json(args: &[&str], cache: &std::path::Path) -> (String, serde_json::Value) {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let out = Command::new(env!("CARGO_BIN_EXE_silo"))
        .arg("plan")
        .args(args)
        .current_dir(root)
        .env("XDG_CACHE_HOME", cache)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    (String::from_utf8_lossy(&out.stderr).into_owned(), j)
}

/// `silo plan --gpus N` prices the GPU time for N cards, the points spread by cost: about a
/// quarter of one card's for a sweep of many similar points on four, and says so.
#[test]
fn plan_prices_several_gpus() {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let cache = std::env::temp_dir().join(format!("silo-gpus-cache-{}", std::process::id()));
    let price = |gpus: &str| {
        let (text, j) = plan_json(&["examples/table1_mu06.silo", "--gpus", gpus], &cache);
        (
            text,
            j["experiments"][0]["cost"]["estimated_seconds"].clone(),
        )
    };
    let (_, one) = price("1");
    let (text, four) = price("4");
    assert_eq!(four["gpus"], 4, "{four}");
    assert!(
        text.contains("on 4 GPUs, the points spread over them by cost"),
        "{text}"
    );
    let (g1, g4) = (one["gpu"].as_f64().unwrap(), four["gpu"].as_f64().unwrap());
    assert!(g4 >= g1 / 4.0 * 0.999 && g4 < g1 / 3.5, "{g1} {g4}");
    // 0 GPUs is refused by the argument parser (exit 2), not priced.
    let out = Command::new(env!("CARGO_BIN_EXE_silo"))
        .args(["plan", "examples/table1_mu06.silo", "--gpus", "0"])
        .current_dir(root)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&cache);
}

/// `silo plan` prices a run before it starts — points, particle-steps per stage, and wall time
/// on this CPU and on one GPU — from documented rates, or from `silo bench` once it has
/// measured this machine (cached per backend under XDG_CACHE_HOME).
#[test]
fn plan_prices_runs_and_bench_measures_the_rate() {
    let cache = std::env::temp_dir().join(format!("silo-bench-cache-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&cache);
    let plan = || plan_json(&["examples/table1_mu06.silo"], &cache);
    let (err, j) = plan();
    assert!(
        err.contains("table1_mu06: 320 points, 6.048e12 particle-steps"),
        "{err}"
    );
    assert!(
        err.contains("≤ 3.024e12") && err.contains("documented"),
        "{err}"
    );
    let est = &j["experiments"][0]["cost"]["estimated_seconds"];
    // 6.048e12 particle-steps at ≤ 3.6e9/s on one GPU: at least 28 minutes.
    assert!(
        est["gpu"].as_f64().unwrap() >= 6.048e12 / 3.6e9 * 0.999,
        "{est}"
    );
    let stages = &j["experiments"][0]["cost"]["stages"];
    assert_eq!(stages[1]["stage"], "settle");
    assert_eq!(stages[1]["upper_bound"], true);
    // Measure (a tiny column, briefly), then the plan uses the measured rate.
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let out = Command::new(env!("CARGO_BIN_EXE_silo"))
        .args([
            "bench", "--grains", "200", "--settle", "0.01", "--steps", "300",
        ])
        .args(["--threads", "1"])
        .current_dir(root)
        .env("XDG_CACHE_HOME", &cache)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rate = m["particle_steps_per_second"].as_f64().unwrap();
    assert!(rate > 1e5, "{m}");
    assert!(cache.join("silo/bench.json").exists());
    let (err, j) = plan();
    assert!(
        err.contains("`silo bench` on this machine (1 threads)"),
        "{err}"
    );
    let cpu = j["experiments"][0]["cost"]["estimated_seconds"]["cpu"]
        .as_f64()
        .unwrap();
    let threads = j["experiments"][0]["cost"]["estimated_seconds"]["cpu_threads"]
        .as_f64()
        .unwrap();
    let want = 6.048e12 / (rate * threads.powf(0.8));
    assert!((cpu / want - 1.0).abs() < 1e-3, "{cpu} vs {want}");
    let _ = std::fs::remove_dir_all(&cache);
}

/// `silo check DIR` visits a folder once, however many symlinks lead back to it (a loop
/// included), and checks each file once.
#[test]
fn check_survives_symlink_loops() {
    let d = std::env::temp_dir().join(format!("silo-links-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("sub")).unwrap();
    std::fs::write(
        d.join("sub/a.silo"),
        "import \"std/paper2018.silo\"\nexperiment a { grains { count = 10 } }\n",
    )
    .unwrap();
    std::os::unix::fs::symlink(&d, d.join("sub/loop")).unwrap();
    std::os::unix::fs::symlink(d.join("sub"), d.join("again")).unwrap();
    let (code, _, err) = silo(&["check", d.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("checked 1 file:"), "{err}");
    let _ = std::fs::remove_dir_all(&d);
}

/// Misspelt units, blocks and stage kinds are named, at the word, with a did-you-mean — not a
/// syntax error at the next brace.
#[test]
fn typos_get_a_did_you_mean() {
    let d = std::env::temp_dir().join(format!("silo-typos-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    for (body, code, at, want) in [
        (
            "silo { width = 20 cms }",
            "E0102",
            ":3:19",
            "did you mean `cm`?",
        ),
        (
            "stage settle { until time > 1e-4 sec }",
            "E0102",
            ":3:34",
            "did you mean `s`?",
        ),
        (
            "grain { count = 10 }",
            "E0102",
            ":3:1",
            "did you mean `grains`?",
        ),
        ("stage setle { }", "E0105", ":3:7", "did you mean `settle`?"),
    ] {
        let f = d.join("t.silo");
        std::fs::write(
            &f,
            format!("import \"std/paper2018.silo\"\nexperiment t {{\n{body}\n  grains {{ count = 10 }}\n}}\n"),
        )
        .unwrap();
        let (code_, _, err) = silo(&["check", f.to_str().unwrap()]);
        assert_eq!(code_, 1, "{body}: {err}");
        assert!(err.contains(&format!("error[{code}]")), "{body}: {err}");
        assert!(err.contains(at), "{body}: {err}");
        assert!(err.contains(want), "{body}: {err}");
        assert!(!err.contains("E0001"), "{body}: {err}");
    }
    let _ = std::fs::remove_dir_all(&d);
}
