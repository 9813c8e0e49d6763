//! `--set`, `silo fit` and `silo plot` end to end on the CPU: `examples/table1_mu06.silo`
//! reduced from the command line to a narrow silo (L = 6 cm) with four heights and three seeds,
//! run, fitted and plotted; the overrides recorded in the manifest; bad input refused with a
//! message that says what is missing.

use std::path::Path;

mod common;
use common::{silo, tmp};

/// `silo run FILE --out OUT --backend cpu --threads 1 --set S…`, which must succeed.
fn run_cpu(file: &str, out: &Path, sets: &[&str]) {
    let o = out.to_str().unwrap();
    let mut args = vec![
        "run",
        file,
        "--out",
        o,
        "--backend",
        "cpu",
        "--threads",
        "1",
    ];
    for s in sets {
        args.extend(["--set", s]);
    }
    let (code, _, err) = silo(&args);
    assert_eq!(code, 0, "{err}");
}

const REDUCED: &[&str] = &[
    "silo.width=6 cm",
    "grains.count=[30, 60, 90, 120]",
    "seed=1..=3",
    "stage.settle.until=kinetic_energy < 1e-7 J or time > 0.4 s",
    "stage.lower.duration=0.06 s",
];

/// Pixel variance of a PNG's bytes after the header, as a cheap "not blank" check: a blank
/// image compresses to a few hundred bytes of near-constant data.
fn not_blank(p: &Path) {
    let b = std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    assert_eq!(&b[1..4], b"PNG", "{} is no PNG", p.display());
    let (w, h) = (
        u32::from_be_bytes([b[16], b[17], b[18], b[19]]),
        u32::from_be_bytes([b[20], b[21], b[22], b[23]]),
    );
    assert!(w >= 300 && h >= 300, "{}: {w}×{h}", p.display());
    assert!(
        b.len() > 8_000,
        "{} is nearly blank ({} bytes)",
        p.display(),
        b.len()
    );
}

#[test]
fn reduced_sweep_is_fitted_and_plotted() {
    let out = tmp("sweep");
    run_cpu("examples/table1_mu06.silo", &out, REDUCED);
    let dir = out.join("table1_mu06");
    // The overrides are in every manifest.
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("point_0000/manifest.json")).unwrap())
            .unwrap();
    assert_eq!(
        m["overrides"].as_array().unwrap().len(),
        5,
        "{}",
        m["overrides"]
    );
    assert_eq!(m["plan"]["silo"]["width"], 6.0);
    let s = &m["summary"];
    assert!(s["column_height"].as_f64().unwrap() < s["column_top"].as_f64().unwrap());
    // silo fit: one series, 4 heights, 3 seeds; K and α finite with errors; files written.
    let d = dir.to_str().unwrap();
    let (code, stdout, err) = silo(&["fit", d, "--bootstrap", "100"]);
    assert_eq!(code, 0, "{stdout}\n{err}");
    assert!(
        stdout.contains("K (α = 1)") && stdout.contains("avalanches"),
        "{stdout}"
    );
    for f in ["fit.json", "fit.parquet", "fit_points.parquet"] {
        assert!(dir.join(f).is_file(), "{f}");
    }
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("fit.json")).unwrap()).unwrap();
    let series = &j["series"][0];
    assert_eq!(series["points"].as_array().unwrap().len(), 4);
    assert_eq!(series["seeds"], 3);
    let k = series["free"]["k"].as_f64().unwrap();
    let a = series["free"]["alpha"].as_f64().unwrap();
    assert!(k > 0.0 && k < 5.0 && a > 0.3 && a < 1.5, "K = {k}, α = {a}");
    assert!(series["free"]["k_err"].as_f64().unwrap() > 0.0);
    // Each detected avalanche is a drop of the base force and a rise of the walls' tangential
    // force in the raw series, inside the lowering stage.
    let mut events = 0;
    for p in 0..12 {
        let d = dir.join(format!("point_{p:04}"));
        let av = silo_analysis::table::read(&d.join("avalanches.parquet")).unwrap();
        let f = silo_analysis::table::read(&d.join("forces.parquet")).unwrap();
        let (t, bn) = (&f.num["time"], &f.num["base_normal"]);
        let wall: Vec<f64> = f.num["left_tangential"]
            .iter()
            .zip(&f.num["right_tangential"])
            .map(|(a, b)| a + b)
            .collect();
        let at = |x: f64| {
            t.iter()
                .position(|&y| y == x)
                .unwrap_or_else(|| panic!("no sample at t = {x}"))
        };
        for k in 0..av.rows {
            let (i, j) = (at(av.num["start"][k]), at(av.num["end"][k]));
            assert!(f.text["stage"][i] == "lower" && f.text["stage"][j] == "lower");
            assert!(
                bn[j] < bn[i] && wall[j] > wall[i],
                "event {k} of {}",
                d.display()
            );
            assert!((bn[j] - bn[i] - av.num["d_base_normal"][k]).abs() < 1e-6 * bn[i].abs());
            events += 1;
        }
    }
    eprintln!("{events} avalanches checked against the raw series");
    // JSON on stdout too.
    let (code, stdout, _) = silo(&["fit", d, "--format", "json", "--bootstrap", "0"]);
    assert_eq!(code, 0);
    let j: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert!(j["series"][0]["free"]["k"].as_f64().unwrap() > 0.0);
    // silo plot: every figure whose tables exist; the missing ones say which probe to add.
    let figs = out.join("figs");
    let (code, stdout, err) = silo(&["plot", d, "--out", figs.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    for f in [
        "fig2", "fig3", "fig5", "fig7a", "fig7b", "fig8a", "fig8b", "fig9a", "fig9b",
    ] {
        not_blank(&figs.join(format!("{f}.png")));
        assert!(stdout.contains(f), "{stdout}");
    }
    assert!(err.contains("probe snapshot"), "{err}");
    let (code, _, err) = silo(&["plot", d, "--figure", "1"]);
    assert_eq!(code, 1);
    assert!(err.contains("add `probe snapshot"), "{err}");
    let (code, _, err) = silo(&[
        "plot",
        d,
        "--figure",
        "3",
        "--svg",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(
        std::fs::read_to_string(figs.join("fig3.svg"))
            .unwrap()
            .contains("<svg")
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// A single run cannot be fitted: the message says what to sweep.
#[test]
fn fit_of_a_single_point_says_what_is_missing() {
    let out = tmp("single");
    run_cpu(
        "examples/quickstart.silo",
        &out,
        &[
            "grains.count=60",
            "silo.width=6 cm",
            "stage.settle.until=kinetic_energy < 1e-7 J or time > 0.2 s",
            "stage.lower.duration=0.01 s",
        ],
    );
    let (code, _, err) = silo(&["fit", out.join("quickstart").to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("single seed"), "{err}");
    let (code, _, err) = silo(&["fit", out.join("nothing-here").to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(err.contains("no such file"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}

/// `--set` errors point into the override with the usual diagnostics; a stage that does not
/// exist is named with the ones that do.
#[test]
fn bad_overrides_are_diagnosed() {
    let f = "examples/table1_mu06.silo";
    let (code, _, err) = silo(&["check", f, "--set", "grains.cout=400"]);
    assert_eq!(code, 1);
    assert!(
        err.contains("E0101") && err.contains("did you mean `grains.count`"),
        "{err}"
    );
    let (code, _, err) = silo(&["check", f, "--set", "grains.count=400 cm"]);
    assert_eq!(code, 1);
    assert!(err.contains("E0201"), "{err}");
    let (code, _, err) = silo(&["plan", f, "--set", "stage.lowr.duration=1 s"]);
    assert_eq!(code, 1);
    assert!(
        err.contains("E0107") && err.contains("fill, settle, lower"),
        "{err}"
    );
    let (code, _, err) = silo(&["check", f, "--set", "seed"]);
    assert_eq!(code, 1);
    assert!(err.contains("has no `=`"), "{err}");
    let (code, _, err) = silo(&["check", f, "--set", "seed=1; grains.count=3"]);
    assert_eq!(code, 1, "{err}");
    // A sweep axis replaced, a scalar that removes an axis, a stage setting, a let.
    let (code, out, err) = silo(&[
        "plan",
        f,
        "--set",
        "grains.count=400",
        "--set",
        "seed=[3, 5]",
        "--set",
        "stage.lower.duration=0.5 s",
    ]);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    let e = &j["experiments"][0];
    assert_eq!(e["points"], 2);
    assert_eq!(e["plans"][1]["seed"], 5);
    assert_eq!(e["plans"][0]["grains"]["count"], 400);
    assert_eq!(e["plans"][0]["stages"][2]["kind"]["duration"], 0.5);
}

/// `silo fit DATA… --out OUT --no-avalanches` prints exactly the committed `docs/reproduction/TABLE`
/// (but the `written:` lines).
fn fit_reproduces(data: &[&str], out: &std::path::Path, table: &str) {
    let mut args = vec!["fit"];
    args.extend(data);
    args.extend(["--out", out.to_str().unwrap(), "--no-avalanches"]);
    let (code, stdout, err) = silo(&args);
    assert_eq!(code, 0, "{err}");
    let got: String = stdout
        .lines()
        .filter(|l| !l.starts_with("written:"))
        .map(|l| format!("{l}\n"))
        .collect();
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let want = std::fs::read_to_string(format!("{root}/docs/reproduction/{table}")).unwrap();
    assert_eq!(
        got, want,
        "docs/reproduction/{table} differs from what the committed data give"
    );
}

/// docs/reproduction.md's Table I is regenerated from the committed data alone, on the CPU:
/// `silo fit` on `docs/reproduction/data/` prints exactly `docs/reproduction/table1.txt`
/// (the bootstrap's draws are seeded, so the whole output is reproducible); likewise the
/// full-lowering table and fig. 6's fit, and the figures render.
#[test]
fn reproduction_table_is_regenerated_from_committed_data() {
    let out = tmp("repro");
    fit_reproduces(
        &[
            "docs/reproduction/data/gpu_mu.parquet",
            "docs/reproduction/data/gpu_dr.parquet",
            "docs/reproduction/data/cpu_mu06",
            "docs/reproduction/data/cpu_mu0204",
        ],
        &out,
        "table1.txt",
    );
    // The full-lowering (5.3 s) campaign's table.
    fit_reproduces(
        &[
            "docs/reproduction/data/gpu_mu_long.parquet",
            "docs/reproduction/data/gpu_dr_long.parquet",
        ],
        &out.join("long"),
        "table1_long.txt",
    );
    // Fig. 6 (the fixed-weight-per-width sweep, on the CPU): its fit over L.
    fit_reproduces(
        &["docs/reproduction/data/cpu_fixed_wl.parquet"],
        &out.join("fwl"),
        "fig6_cpu.txt",
    );
    // The second half, part 1 (GPU, 12e6 steps): the L = 40 cm and R_ave = 0.25 cm rows, their
    // window tables, and fig. 6 over L = 10 … 80 cm (CPU and GPU widths merged).
    fit_reproduces(
        &[
            "docs/reproduction/data/gpu_width40",
            "docs/reproduction/data/gpu_radius025",
        ],
        &out.join("wr"),
        "table1_width_radius.txt",
    );
    // Part 2 (GPU, 15e6 steps): the L = 60 cm and R_ave = 0.167 cm rows and their windows.
    fit_reproduces(
        &[
            "docs/reproduction/data/gpu_width60",
            "docs/reproduction/data/gpu_radius0167",
        ],
        &out.join("36k"),
        "table1_36k.txt",
    );
    // Parts 3 and 4 (GPU, 18e6 steps, 64 000 grains): the L = 80 cm and R_ave = 0.125 cm rows
    // and their windows.
    fit_reproduces(
        &[
            "docs/reproduction/data/gpu_width80",
            "docs/reproduction/data/gpu_radius0125",
        ],
        &out.join("64k"),
        "table1_64k.txt",
    );
    for (row, longest) in [
        ("width40", 7),
        ("radius025", 7),
        ("width60", 9),
        ("radius0167", 9),
        ("width80", 11),
        ("radius0125", 11),
    ] {
        let windows: Vec<String> = (1..=longest)
            .map(|t| format!("docs/reproduction/data/windows/{row}/T={t}s.parquet"))
            .collect();
        let refs: Vec<&str> = windows.iter().map(String::as_str).collect();
        fit_reproduces(
            &refs,
            &out.join(format!("w_{row}")),
            &format!("windows_{row}.txt"),
        );
    }
    fit_reproduces(
        &["docs/reproduction/data/fixed_wl_10_80.parquet"],
        &out.join("fwl80"),
        "fig6_10_80.txt",
    );
    // And the figures that need only committed data render.
    let figs = out.join("figs");
    let (code, _, err) = silo(&[
        "plot",
        "docs/reproduction/data/gpu_mu06_n4000",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    for f in ["fig7a", "fig8a", "fig9a", "fig10a"] {
        not_blank(&figs.join(format!("{f}.png")));
    }
    let (code, _, err) = silo(&[
        "plot",
        "docs/reproduction/data/cpu_fixed_wl.parquet",
        "--figure",
        "6",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    not_blank(&figs.join("fig6.png"));
    // Fig. 12 from the two new rows (their tallest columns' wall profiles), and figs. 5, 11.
    let (code, _, err) = silo(&[
        "plot",
        "docs/reproduction/data/gpu_radius025",
        "--with",
        "docs/reproduction/data/gpu_width40",
        "--figure",
        "12",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    not_blank(&figs.join("fig12a.png"));
    not_blank(&figs.join("fig12b.png"));
    let (code, _, err) = silo(&[
        "plot",
        "docs/reproduction/data/gpu_mu06_long.parquet",
        "--with",
        "docs/reproduction/data/gpu_width40",
        "--figure",
        "5",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    not_blank(&figs.join("fig5.png"));
    let _ = std::fs::remove_dir_all(&out);
}

/// Fig. 6 from a fixed-weight-per-width sweep (`examples/paper/fixed_wl.silo` reduced to three
/// narrow widths, two seeds): the α = 1 fit over L gives a positive K with an error, in the
/// plot and from `silo fit`.
#[test]
fn fixed_weight_sweep_gives_fig6() {
    let out = tmp("fwl");
    run_cpu(
        "examples/paper/fixed_wl.silo",
        &out,
        &[
            "silo.width=[4 cm, 6 cm, 8 cm]",
            "grains.count=10 * silo.width / 1 cm",
            "seed=1..=2",
            "stage.settle.until=kinetic_energy < 1e-7 J or time > 0.3 s",
            "stage.lower.duration=0.03 s",
        ],
    );
    let figs = out.join("figs");
    let (code, stdout, err) = silo(&[
        "plot",
        out.join("paper_fixed_wl").to_str().unwrap(),
        "--figure",
        "6",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("fig6.png"));
    not_blank(&figs.join("fig6.png"));
    // `silo fit` on the same sweep fits over the width (not three one-height series).
    let (code, stdout, err) = silo(&["fit", out.join("paper_fixed_wl").to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("K (α = 1) = "), "{stdout}");
    assert!(stdout.contains("3 widths, 2 seeds, 6 runs"), "{stdout}");
    assert!(!err.contains("error"), "{err}");
    assert!(out.join("paper_fixed_wl/fit_widths.parquet").is_file());
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("paper_fixed_wl/fit.json")).unwrap(),
    )
    .unwrap();
    let k = json["width_sweeps"][0]["fit"]["k"].as_f64().unwrap();
    assert!(k > 0.0 && k.is_finite(), "{k}");
    let _ = std::fs::remove_dir_all(&out);
}

/// Fig. 1 from a real snapshot: `examples/paper/mu.silo` (which takes one snapshot per 1e6 steps
/// of lowering) reduced to one 40-grain column in a 6 cm silo.
#[test]
fn snapshot_gives_fig1() {
    let out = tmp("fig1");
    run_cpu(
        "examples/paper/mu.silo",
        &out,
        &[
            "grains.friction=0.6",
            "grains.count=40",
            "seed=1",
            "silo.width=6 cm",
            "stage.settle.until=kinetic_energy < 1e-7 J or time > 0.2 s",
            "stage.lower.duration=0.7 s",
        ],
    );
    let figs = out.join("figs");
    let (code, stdout, err) = silo(&[
        "plot",
        out.join("paper_mu").to_str().unwrap(),
        "--figure",
        "1",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("fig1.png"));
    not_blank(&figs.join("fig1.png"));
    // A snapshot that is no silo dump is refused with a message, not drawn as nothing.
    let snaps = out.join("paper_mu/snapshots");
    for e in std::fs::read_dir(&snaps).unwrap() {
        std::fs::write(
            e.unwrap().path(),
            "ITEM: ATOMS id radius x y z\nnot numbers\n",
        )
        .unwrap();
    }
    let (code, _, err) = silo(&[
        "plot",
        out.join("paper_mu").to_str().unwrap(),
        "--figure",
        "1",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 1);
    assert!(err.contains("holds no readable grains"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}

/// `silo run DIR --resume` re-applies the run's `--set` overrides from its manifest: without
/// them the plan would differ from the checkpoint's and the resume would be refused.
#[test]
fn resume_reapplies_the_overrides() {
    let out = tmp("resume");
    run_cpu(
        "examples/quickstart.silo",
        &out,
        &[
            "grains.count=50",
            "silo.width=6 cm",
            "stage.settle.until=kinetic_energy < 1e-7 J or time > 0.1 s",
            "stage.lower.duration=0.01 s",
        ],
    );
    let dir = out.join("quickstart");
    let (code, _, err) = silo(&["run", dir.to_str().unwrap(), "--resume", "--backend", "cpu"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        err.contains("with the run's overrides") && err.contains("already completed"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// `silo fit FILE.parquet` only reads the file: without `--out` its fit goes to the current
/// folder, never beside the input (which may be committed data); a results folder keeps its own.
#[test]
fn fit_of_a_file_writes_to_the_current_folder() {
    let cwd = tmp("fitcwd");
    let input = Path::new(common::ROOT).join("docs/reproduction/data/gpu_mu_long.parquet");
    let beside = input.parent().unwrap().join("fit.json");
    let had = beside.exists();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_silo"))
        .args([
            "fit",
            input.to_str().unwrap(),
            "--no-avalanches",
            "--bootstrap",
            "0",
        ])
        .current_dir(&cwd)
        .env("CI", "1")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in ["fit.json", "fit.parquet", "fit_points.parquet"] {
        assert!(cwd.join(f).is_file(), "{f} not in the current folder");
    }
    assert_eq!(beside.exists(), had, "silo fit wrote beside its input");
    let _ = std::fs::remove_dir_all(&cwd);
}

/// The wall friction's mobilisation from real wall contacts (the committed μ = 0.6, N = 4000 GPU
/// points with the `wall_force_distribution` probe): printed and written even though one height
/// cannot be fitted, with figures inside their bounds; and fig. 12 laying two folders over each
/// other (`--with`), fig. 3 with a second data set.
#[test]
fn mobilisation_and_figures_from_several_folders() {
    let out = tmp("mobil");
    let d = "docs/reproduction/data/gpu_mu06_n4000";
    let (code, stdout, err) = silo(&["fit", d, "--out", out.to_str().unwrap(), "--no-avalanches"]);
    assert_eq!(code, 1, "one height is not fittable: {err}");
    assert!(stdout.contains("wall friction mobilisation"), "{stdout}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap();
    let pts = j["mobilisation"][0]["per_point"].as_array().unwrap();
    assert_eq!(pts.len(), 3);
    for p in pts {
        let m = &p[1]["all"];
        let (s, a) = (
            m["signed"].as_f64().unwrap(),
            m["absolute"].as_f64().unwrap(),
        );
        assert!(s > 0.0 && s <= a && a <= 1.0 + 1e-9, "{m}");
        assert!(m["contacts"].as_u64().unwrap() > 1000, "{m}");
    }
    assert!(out.join("mobilisation.parquet").is_file());
    let figs = out.join("figs");
    let (code, _, err) = silo(&[
        "plot",
        d,
        "--with",
        d,
        "--figure",
        "12",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    not_blank(&figs.join("fig12a.png"));
    not_blank(&figs.join("fig12b.png"));
    let (code, _, err) = silo(&[
        "plot",
        "docs/reproduction/data/gpu_mu_long.parquet",
        "--with",
        "docs/reproduction/data/gpu_dr_long.parquet",
        "--figure",
        "3",
        "--out",
        figs.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{err}");
    not_blank(&figs.join("fig3.png"));
    let (code, _, err) = silo(&["plot", d, "--with", "no/such/folder", "--figure", "12"]);
    assert_eq!(code, 2);
    assert!(err.contains("no such folder: no/such/folder"), "{err}");
    let _ = std::fs::remove_dir_all(&out);
}
