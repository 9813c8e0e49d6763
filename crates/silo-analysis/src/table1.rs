//! Table I from results: what `silo fit` does, as a function returning data — load the
//! points, fit each series (K, α with errors), the width sweeps over L (fig. 6), the avalanche
//! statistics and the wall friction's mobilisation, and write fit.json, fit.parquet and
//! fit_points.parquet.

use crate::avalanche::{self, Detector};
use crate::column::{self, TallestColumn};
use crate::fit::{FitOptions, RhoB, SeriesFit, WidthFit, fit_all, fit_width_sweep, width_sweeps};
use crate::mobilisation::{self, SeriesMobilisation};
use crate::points;
use crate::report::{self, AvalancheSummary};
use std::path::{Path, PathBuf};

/// What to fit.
#[derive(Debug, Clone)]
pub struct Table1Request {
    /// Results: experiment folders, folders of experiments, or `summary.parquet` files.
    pub paths: Vec<PathBuf>,
    /// Where the fit files go (default: the first path when it is a folder; the current folder
    /// when it is a file, which is only read).
    pub out: Option<PathBuf>,
    /// Bulk density in the law.
    pub rho_b: RhoB,
    /// The sweep axis that sets the column height.
    pub axis: String,
    /// Bootstrap replicates over seeds (0: none).
    pub bootstrap: usize,
    /// The avalanche detector.
    pub detector: Detector,
    /// Whether to detect avalanches.
    pub avalanches: bool,
}

impl Table1Request {
    /// `silo fit PATHS` with every option at its default.
    pub fn new(paths: Vec<PathBuf>) -> Self {
        Table1Request {
            paths,
            out: None,
            rho_b: RhoB::Mean,
            axis: "grains.count".into(),
            bootstrap: 1000,
            detector: Detector::default(),
            avalanches: true,
        }
    }
}

/// What [`table1`] found and wrote.
#[derive(Debug, Clone)]
pub struct Table1 {
    /// One fit per series over the height.
    pub fits: Vec<SeriesFit>,
    /// One fit per sweep over the width.
    pub widths: Vec<WidthFit>,
    /// Avalanche statistics per series.
    pub avalanches: Vec<AvalancheSummary>,
    /// Wall friction mobilisation per series.
    pub mobilisation: Vec<SeriesMobilisation>,
    /// The tallest column of each series over the height: σ_zz / ρ_b g H, internal stress peaks.
    pub columns: Vec<TallestColumn>,
    /// Notes (points left out, fits that failed).
    pub notes: Vec<String>,
    /// Fits that failed.
    pub errors: Vec<String>,
    /// The folder of fit.json and the tables.
    pub out: PathBuf,
}

impl Table1 {
    /// Whether anything was fitted.
    pub fn fitted(&self) -> bool {
        !self.fits.is_empty() || !self.widths.is_empty()
    }
}

/// Why [`table1`] gave nothing.
#[derive(Debug, thiserror::Error)]
pub enum Table1Error {
    /// The results cannot be read.
    #[error("{0}")]
    Load(String),
    /// No run completed.
    #[error("no completed run to fit in {0}")]
    NothingCompleted(String),
    /// The fit files cannot be written.
    #[error("{0}")]
    Write(String),
}

/// Fits the results of `a`; notes and errors along the way go to `say` (as `note: …` and
/// `error: …` lines) as well as into the result.
pub fn table1(a: &Table1Request, say: &dyn Fn(&str)) -> Result<Table1, Table1Error> {
    let rows = points::load_sets(&a.paths).map_err(|e| Table1Error::Load(e.to_string()))?;
    let (rows, mut notes) = points::completed(rows);
    for n in &notes {
        say(&format!("note: {n}"));
    }
    if rows.is_empty() {
        let shown: Vec<String> = a.paths.iter().map(|x| x.display().to_string()).collect();
        return Err(Table1Error::NothingCompleted(shown.join(", ")));
    }
    let opt = FitOptions {
        axis: a.axis.clone(),
        rho_b: a.rho_b,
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
        say(&format!("error: {e}"));
    }
    notes.extend(errors.iter().cloned());
    // Avalanches, per series, from the points' forces.parquet.
    let det = a.detector;
    let mut aval = Vec::new();
    if a.avalanches {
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
                    Err(e) => say(&format!("note: avalanches of {}: {e}", dir.display())),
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
    // Wall friction mobilisation, per series, from the points' wall_forces.parquet (the
    // `wall_force_distribution` probe); series whose points have none are left out.
    let mut mobil = Vec::new();
    let mut columns = Vec::new();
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
                Err(e) => say(&format!(
                    "note: wall friction mobilisation of {}: {e}",
                    dir.display()
                )),
            }
        }
        // (A width sweep's rows are not here: its columns are one per width.)
        columns.extend(column::tallest(&label, runs, say));
        if !per_point.is_empty() {
            mobil.push(mobilisation::SeriesMobilisation {
                label,
                points: per_point.len(),
                per_point,
            });
        }
    }
    // A results folder takes its own fit; a summary file named on its own is only read (it may
    // be committed data, or another user's), so its fit goes to the current folder.
    let out = a.out.clone().unwrap_or_else(|| {
        let p: &Path = &a.paths[0];
        if p.is_file() {
            PathBuf::from(".")
        } else {
            p.to_path_buf()
        }
    });
    let fitted = !fits.is_empty() || !widths.is_empty();
    if fitted || !mobil.is_empty() || !columns.is_empty() {
        report::write(&out, &fits, &widths, &aval, &mobil, &columns, &notes)
            .map_err(|e| Table1Error::Write(e.to_string()))?;
    }
    Ok(Table1 {
        fits,
        widths,
        avalanches: aval,
        mobilisation: mobil,
        columns,
        notes,
        errors,
        out,
    })
}

impl Table1 {
    /// The fits as `silo fit` prints them: Table I, the details per series, the width sweeps,
    /// the tallest columns, the avalanche lines and the mobilisation table (`bootstrap`: the
    /// draws behind "boot").
    pub fn human(&self, bootstrap: usize) -> String {
        use std::fmt::Write as _;
        let (fits, widths, aval, mobil) = (
            &self.fits,
            &self.widths,
            &self.avalanches,
            &self.mobilisation,
        );
        let fitted = self.fitted();
        let mut o = String::new();
        if !fits.is_empty() {
            let _ = writeln!(
                o,
                "Janssen fit  σ_zz(H) = α ρ_b g λ (1 − e^(−H/λ)),  λ = L/(2 μ_w K)   (errors: covariance × max(1, χ²/dof); boot: {} bootstrap draws over seeds)\n",
                bootstrap
            );
            o.push_str(&report::table_text(fits));
            o.push('\n');
            o.push_str(&report::details(fits));
        }
        if !self.columns.is_empty() {
            if !fits.is_empty() {
                o.push('\n');
            }
            o.push_str(&column::text(&self.columns));
        }
        if !widths.is_empty() {
            if !fits.is_empty() {
                o.push('\n');
            }
            let _ = writeln!(
                o,
                "Janssen fit over the width at α = 1  σ_zz(L) = ρ_b g λ (1 − e^(−H/λ)),  λ = L/(2 μ_w K), each L at its own mean H (fig. 6; errors: covariance × max(1, χ²/dof), boot: {} draws over seeds)\n",
                bootstrap
            );
            o.push_str(&report::width_text(widths));
        }
        for s in aval {
            let _ = writeln!(
                o,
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
                o.push('\n');
            }
            o.push_str(&report::mobilisation_text(mobil));
        }
        let _ = writeln!(o, "\nwritten: {}", self.out.join("fit.json").display());
        o
    }
}
