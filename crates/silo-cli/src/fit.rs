//! `silo fit`: the paper's Table I from a sweep's results — Janssen K and α with errors per
//! series, the α = 1 fit, and the avalanche statistics of the lowering stages.

use silo_analysis::avalanche::{self, Detector};
use silo_analysis::fit::{FitOptions, RhoB, fit_all, fit_width_sweep, width_sweeps};
use silo_analysis::report::{self, AvalancheSummary};
use silo_analysis::{mobilisation, points};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Options of `silo fit`.
#[derive(clap::Args)]
pub struct FitArgs {
    /// Results: an experiment's folder (as `silo run` printed it), a folder of experiments, or
    /// `summary.parquet` files; several are merged.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Where fit.json, fit.parquet and fit_points.parquet go (default: the results folder when
    /// the first path is one; the current folder when it is a file, which is only read).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Output: a table like the paper's Table I, or JSON on stdout.
    #[arg(long, default_value = "human", value_parser = ["human", "json"])]
    pub format: String,
    /// Bulk density in the law: the series' mean (the paper's) or each height's own.
    #[arg(long, default_value = "mean", value_parser = ["mean", "per-point"])]
    pub rho_b: String,
    /// The sweep axis that sets the column height.
    #[arg(long, default_value = "grains.count")]
    pub axis: String,
    /// Bootstrap replicates over seeds (0: none).
    #[arg(long, default_value_t = 1000)]
    pub bootstrap: usize,
    /// Avalanche detector: window of the change [samples].
    #[arg(long, default_value_t = Detector::default().window)]
    pub window: usize,
    /// Avalanche detector: base-force drop [robust σ of its windowed change].
    #[arg(long, default_value_t = Detector::default().threshold)]
    pub threshold: f64,
    /// Avalanche detector: simultaneous wall tangential rise [robust σ].
    #[arg(long, default_value_t = Detector::default().wall_threshold)]
    pub wall_threshold: f64,
    /// Skip avalanche detection.
    #[arg(long)]
    pub no_avalanches: bool,
}

impl FitArgs {
    /// `silo fit PATHS` with every option at its default.
    pub fn defaults(paths: Vec<PathBuf>) -> FitArgs {
        let d = Detector::default();
        FitArgs {
            paths,
            out: None,
            format: "human".into(),
            rho_b: "mean".into(),
            axis: "grains.count".into(),
            bootstrap: 1000,
            window: d.window,
            threshold: d.threshold,
            wall_threshold: d.wall_threshold,
            no_avalanches: false,
        }
    }
}

pub fn fit_cmd(a: FitArgs) -> ExitCode {
    let rows = match points::load_sets(&a.paths) {
        Ok(r) => r,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let (rows, mut notes) = points::completed(rows);
    for n in &notes {
        errln!("note: {n}");
    }
    if rows.is_empty() {
        errln!("error: no completed run to fit in {}", show(&a.paths));
        return ExitCode::from(1);
    }
    let opt = FitOptions {
        axis: a.axis.clone(),
        rho_b: if a.rho_b == "mean" {
            RhoB::Mean
        } else {
            RhoB::PerPoint
        },
        bootstrap: a.bootstrap,
        ..FitOptions::default()
    };
    // Sweeps over the width with one column per width (fig. 6) are fitted over L; the rest as
    // Table I series over the height.
    let (sweeps, rows) = width_sweeps(&rows, &opt.axis);
    let (fits, mut errors) = if rows.is_empty() {
        (Vec::new(), Vec::new())
    } else {
        fit_all(&rows, &opt)
    };
    let mut widths = Vec::new();
    for s in &sweeps {
        match fit_width_sweep(s, &opt) {
            Ok(w) => widths.push(w),
            Err(e) => errors.push(e.to_string()),
        }
    }
    for e in &errors {
        errln!("error: {e}");
    }
    notes.extend(errors.iter().cloned());
    // Avalanches, per series, from the points' forces.parquet.
    let det = Detector {
        window: a.window,
        threshold: a.threshold,
        wall_threshold: a.wall_threshold,
    };
    let mut aval = Vec::new();
    if !a.no_avalanches {
        for f in &fits {
            let mut events = Vec::new();
            let (mut runs, mut dur, mut disp) = (0, 0.0, 0.0);
            for r in rows
                .iter()
                .filter(|r| r.series_name() == f.experiment && r.series_key(&opt.axis) == f.key)
            {
                let Some(dir) = Path::new(&r.source)
                    .parent()
                    .filter(|_| r.source.ends_with("manifest.json"))
                else {
                    continue;
                };
                match avalanche::for_point(dir, &det) {
                    Ok(Some(pe)) => {
                        runs += 1;
                        dur += pe.duration;
                        disp += pe.displacement;
                        events.extend(pe.events);
                    }
                    Ok(None) => {}
                    Err(e) => errln!("note: avalanches of {}: {e}", dir.display()),
                }
            }
            if runs > 0 {
                let sizes: Vec<f64> = events.iter().map(|e| -e.d_base).collect();
                aval.push(AvalancheSummary {
                    label: f.label.clone(),
                    runs,
                    events: events.len(),
                    rate_per_cm: events.len() as f64 / disp,
                    rate_per_s: events.len() as f64 / dur,
                    sizes: avalanche::size_stats(&sizes),
                    histogram: avalanche::log_histogram(&sizes, 12),
                });
            }
        }
    }
    // A results folder takes its own fit; a summary file named on its own is only read (it may
    // be committed data, or another user's), so its fit goes to the current folder.
    // Wall friction mobilisation, per series, from the points' wall_forces.parquet (the
    // `wall_force_distribution` probe); series whose points have none are left out.
    let mut mobil = Vec::new();
    let mut groups: std::collections::BTreeMap<(String, String), Vec<&points::PointRow>> =
        Default::default();
    for r in &rows {
        let key = serde_json::to_string(&r.series_key(&opt.axis)).unwrap_or_default();
        groups.entry((r.series_name(), key)).or_default().push(r);
    }
    for ((name, _), runs) in &groups {
        let key = runs[0].series_key(&opt.axis);
        let label = fits
            .iter()
            .find(|f| &f.experiment == name && f.key == key)
            .map(|f| f.label.clone())
            .unwrap_or_else(|| {
                let k: Vec<String> = key.iter().map(|(k, v)| format!("{k} = {v}")).collect();
                if k.is_empty() {
                    name.clone()
                } else {
                    format!("{name}: {}", k.join(", "))
                }
            });
        let mut per_point = Vec::new();
        for r in runs {
            let Some(dir) = Path::new(&r.source)
                .parent()
                .filter(|_| r.source.ends_with("manifest.json"))
            else {
                continue;
            };
            match mobilisation::for_point(dir, r.wall_friction, r.column_height) {
                Ok(Some(p)) => per_point.push((r.axis_value(&opt.axis), p)),
                Ok(None) => {}
                Err(e) => errln!("note: wall friction mobilisation of {}: {e}", dir.display()),
            }
        }
        if !per_point.is_empty() {
            mobil.push(mobilisation::SeriesMobilisation {
                label,
                points: per_point.len(),
                per_point,
            });
        }
    }
    let out = a.out.clone().unwrap_or_else(|| {
        let p = &a.paths[0];
        if p.is_file() {
            PathBuf::from(".")
        } else {
            p.clone()
        }
    });
    let fitted = !fits.is_empty() || !widths.is_empty();
    if (fitted || !mobil.is_empty())
        && let Err(e) = report::write(&out, &fits, &widths, &aval, &mobil, &notes)
    {
        errln!("error: {e}");
        return ExitCode::from(1);
    }
    if a.format == "json" {
        let j = serde_json::json!({"series": fits, "width_sweeps": widths, "avalanches": aval, "mobilisation": mobil, "notes": notes});
        outln!("{}", serde_json::to_string_pretty(&j).unwrap_or_default());
    } else if fitted || !mobil.is_empty() {
        if !fits.is_empty() {
            outln!(
                "Janssen fit  σ_zz(H) = α ρ_b g λ (1 − e^(−H/λ)),  λ = L/(2 μ_w K)   (errors: covariance × max(1, χ²/dof); boot: {} bootstrap draws over seeds)\n",
                a.bootstrap
            );
            out!("{}", report::table_text(&fits));
            outln!();
            out!("{}", report::details(&fits));
        }
        if !widths.is_empty() {
            if !fits.is_empty() {
                outln!();
            }
            outln!(
                "Janssen fit over the width at α = 1  σ_zz(L) = ρ_b g λ (1 − e^(−H/λ)),  λ = L/(2 μ_w K), each L at its own mean H (fig. 6; errors: covariance × max(1, χ²/dof), boot: {} draws over seeds)\n",
                a.bootstrap
            );
            out!("{}", report::width_text(&widths));
        }
        for s in &aval {
            outln!(
                "avalanches {}: {} in {} runs, {:.2} per cm of base travel ({:.2}/s); mean |ΔF_base| {:.3e} dyn; size law: {} (log-likelihood exp {:.1} vs power {:.1}, τ = {:.2})",
                s.label,
                s.events,
                s.runs,
                s.rate_per_cm,
                s.rate_per_s,
                s.sizes.mean,
                if s.sizes.count < 2 {
                    "too few events"
                } else if s.sizes.exp_loglik >= s.sizes.power_loglik {
                    "exponential"
                } else {
                    "power law"
                },
                s.sizes.exp_loglik,
                s.sizes.power_loglik,
                s.sizes.power_tau
            );
        }
        if !mobil.is_empty() {
            if fitted {
                outln!();
            }
            out!("{}", report::mobilisation_text(&mobil));
        }
        outln!("\nwritten: {}", out.join("fit.json").display());
    }
    if !fitted || !errors.is_empty() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

fn show(p: &[PathBuf]) -> String {
    p.iter()
        .map(|x| x.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}
