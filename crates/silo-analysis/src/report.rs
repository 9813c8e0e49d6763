//! What `silo fit` prints and writes: a table like the paper's Table I, `fit.json` (everything,
//! residuals included) and `fit.parquet` (one row per series) plus `fit_points.parquet` (one
//! row per height).

use crate::Result;
use crate::avalanche::SizeStats;
use crate::fit::{SeriesFit, WidthFit, num};
use crate::table::{self, Column};
use std::path::Path;

/// `value ± err` with the error's two significant digits deciding the decimals.
pub fn pm(v: f64, e: f64) -> String {
    if !v.is_finite() {
        return "—".into();
    }
    if !(e.is_finite() && e > 0.0) {
        return format!("{v:.3}");
    }
    let d = (-(e.log10().floor()) + 1.0).clamp(0.0, 8.0) as usize;
    format!("{v:.d$} ± {e:.d$}")
}

/// The human table: one row per series, like the paper's Table I.
pub fn table_text(fits: &[SeriesFit]) -> String {
    let mut rows = vec![[
        "series".to_string(),
        "K".into(),
        "α".into(),
        "K (boot)".into(),
        "α (boot)".into(),
        "K (α = 1)".into(),
        "ρ_b [g/cm²]".into(),
        "χ²/dof".into(),
        "heights".into(),
        "seeds".into(),
    ]];
    for f in fits {
        rows.push([
            f.label.clone(),
            pm(f.free.k, f.free.k_err),
            pm(f.free.alpha, f.free.alpha_err),
            pm(f.free.k, f.free.k_err_boot),
            pm(f.free.alpha, f.free.alpha_err_boot),
            pm(f.alpha1.k, f.alpha1.k_err),
            pm(f.rho_b, f.rho_b_sem),
            format!("{:.2}", f.free.chi2_dof()),
            f.points.len().to_string(),
            f.seeds.to_string(),
        ]);
    }
    let widths: Vec<usize> = (0..10)
        .map(|c| rows.iter().map(|r| r[c].chars().count()).max().unwrap_or(0))
        .collect();
    let mut out = String::new();
    for (i, r) in rows.iter().enumerate() {
        let line: Vec<String> = r
            .iter()
            .zip(&widths)
            .map(|(s, w)| format!("{s}{}", " ".repeat(w - s.chars().count())))
            .collect();
        out.push_str(line.join("  ").trim_end());
        out.push('\n');
        if i == 0 {
            out.push_str(&"-".repeat(widths.iter().sum::<usize>() + 2 * 9));
            out.push('\n');
        }
    }
    out
}

/// Per-series avalanche statistics, for fit.json.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AvalancheSummary {
    /// The series label.
    pub label: String,
    /// Runs with a wall-force series.
    pub runs: usize,
    /// Events in all runs.
    pub events: usize,
    /// Events per cm of base displacement (all runs together) [1/cm].
    pub rate_per_cm: f64,
    /// Events per second of lowering [1/s].
    pub rate_per_s: f64,
    /// Size (|ΔF_base|) statistics.
    pub sizes: SizeStats,
    /// Histogram of sizes: (bin low, bin high [dyn], count), logarithmic bins.
    pub histogram: Vec<(f64, f64, usize)>,
}

/// The width sweeps (fig. 6): one line per sweep, then its widths.
pub fn width_text(fits: &[WidthFit]) -> String {
    let mut s = String::new();
    for f in fits {
        s.push_str(&format!(
            "{}: K (α = 1) = {} (boot ± {}), χ²/dof = {:.2}, ρ_b = {:.4} g/cm², mean H = {:.2} cm; {} widths, {} seeds, {} runs\n",
            f.label,
            pm(f.fit.k, f.fit.k_err),
            pm(f.fit.k, f.fit.k_err_boot)
                .split_once("± ")
                .map_or("—".to_string(), |(_, e)| e.to_string()),
            f.fit.chi2_dof(),
            f.rho_b,
            f.mean_height,
            f.points.len(),
            f.seeds,
            f.runs
        ));
        s.push_str(
            "    L [cm]  runs  H [cm]            σ_zz [dyn/cm]         model [dyn/cm]  K alone\n",
        );
        for p in &f.points {
            let model = f.model(p);
            let alone = if p.k_alone.is_finite() {
                pm(p.k_alone, p.k_alone_err)
            } else {
                "— (σ_zz ≥ hydrostatic)".to_string()
            };
            s.push_str(&format!(
                "    {:<6}  {:<4}  {:<16}  {:<20}  {:<14.4e}  {alone}\n",
                num(p.width),
                p.runs,
                pm(p.height, p.height_sem),
                format!("{:.4e} ± {:.1e}", p.stress, p.stress_sem),
                model
            ));
        }
    }
    s
}

/// Writes fit.json, fit.parquet and fit_points.parquet into `dir` (and fit_widths.parquet
/// when there are width sweeps).
pub fn write(
    dir: &Path,
    fits: &[SeriesFit],
    widths: &[WidthFit],
    avalanches: &[AvalancheSummary],
    mobilisation: &[crate::mobilisation::SeriesMobilisation],
    columns: &[crate::column::TallestColumn],
    notes: &[String],
) -> Result<()> {
    if !mobilisation.is_empty() {
        crate::mobilisation::write(&dir.join("mobilisation.parquet"), mobilisation)?;
    }
    let json = serde_json::json!({
        "model": "sigma_zz(H) = alpha * rho_b * g * lambda * (1 - exp(-H/lambda)), lambda = L / (2 mu_w K)",
        "units": "CGS (cm, g, s; stress in dyn/cm)",
        "series": fits,
        "width_sweeps": widths,
        "avalanches": avalanches,
        "mobilisation": mobilisation,
        "tallest_columns": columns,
        "notes": notes,
    });
    let bytes = serde_json::to_vec_pretty(&json).unwrap_or_default();
    silo_io::write_atomic(&dir.join("fit.json"), &bytes).map_err(|e| {
        crate::AnalysisError::File {
            path: dir.join("fit.json").display().to_string(),
            message: e.to_string(),
        }
    })?;
    let col = |n: &'static str, u: &'static str, f: &dyn Fn(&SeriesFit) -> f64| {
        Column::F64(n, u, fits.iter().map(f).collect())
    };
    table::write(
        &dir.join("fit.parquet"),
        vec![
            Column::Str(
                "experiment",
                fits.iter().map(|f| f.experiment.clone()).collect(),
            ),
            Column::Str("series", fits.iter().map(|f| f.label.clone()).collect()),
            Column::Str(
                "key",
                fits.iter()
                    .map(|f| serde_json::to_string(&f.key).unwrap_or_default())
                    .collect(),
            ),
            col("width", "cm", &|f| f.width),
            col("friction", "", &|f| f.friction),
            col("wall_friction", "", &|f| f.wall_friction),
            col("radius_mean", "cm", &|f| f.radius_mean),
            col("radius_half_width", "cm", &|f| f.radius_half_width),
            col("k", "", &|f| f.free.k),
            col("k_err", "", &|f| f.free.k_err),
            col("k_err_boot", "", &|f| f.free.k_err_boot),
            col("alpha", "", &|f| f.free.alpha),
            col("alpha_err", "", &|f| f.free.alpha_err),
            col("alpha_err_boot", "", &|f| f.free.alpha_err_boot),
            col("chi2_dof", "", &|f| f.free.chi2_dof()),
            col("k_alpha1", "", &|f| f.alpha1.k),
            col("k_alpha1_err", "", &|f| f.alpha1.k_err),
            col("k_alpha1_err_boot", "", &|f| f.alpha1.k_err_boot),
            col("chi2_dof_alpha1", "", &|f| f.alpha1.chi2_dof()),
            col("rho_b", "g/cm^2", &|f| f.rho_b),
            col("rho_b_sem", "g/cm^2", &|f| f.rho_b_sem),
            col("heights", "", &|f| f.points.len() as f64),
            col("seeds", "", &|f| f.seeds as f64),
            col("runs", "", &|f| f.runs as f64),
        ],
    )?;
    let pts: Vec<(&SeriesFit, &crate::fit::HeightPoint)> = fits
        .iter()
        .flat_map(|f| f.points.iter().map(move |p| (f, p)))
        .collect();
    let pc = |n: &'static str, u: &'static str, g: &dyn Fn(&crate::fit::HeightPoint) -> f64| {
        Column::F64(n, u, pts.iter().map(|(_, p)| g(p)).collect())
    };
    table::write(
        &dir.join("fit_points.parquet"),
        vec![
            Column::Str("series", pts.iter().map(|(f, _)| f.label.clone()).collect()),
            pc("axis_value", "", &|p| p.axis_value),
            pc("runs", "", &|p| p.runs as f64),
            pc("height", "cm", &|p| p.height),
            pc("height_sem", "cm", &|p| p.height_sem),
            pc("stress", "dyn/cm", &|p| p.stress),
            pc("stress_sem", "dyn/cm", &|p| p.stress_sem),
            pc("rho_b", "g/cm^2", &|p| p.rho_b),
            pc("model", "dyn/cm", &|p| p.model),
            pc("residual", "", &|p| p.residual),
            pc("model_alpha1", "dyn/cm", &|p| p.model_alpha1),
        ],
    )?;
    if !widths.is_empty() {
        let rows: Vec<(&WidthFit, &crate::fit::WidthPoint)> = widths
            .iter()
            .flat_map(|f| f.points.iter().map(move |p| (f, p)))
            .collect();
        let wc = |n: &'static str,
                  u: &'static str,
                  g: &dyn Fn(&WidthFit, &crate::fit::WidthPoint) -> f64| {
            Column::F64(n, u, rows.iter().map(|(f, p)| g(f, p)).collect())
        };
        table::write(
            &dir.join("fit_widths.parquet"),
            vec![
                Column::Str(
                    "series",
                    rows.iter().map(|(f, _)| f.label.clone()).collect(),
                ),
                wc("width", "cm", &|_, p| p.width),
                wc("runs", "", &|_, p| p.runs as f64),
                wc("height", "cm", &|_, p| p.height),
                wc("height_sem", "cm", &|_, p| p.height_sem),
                wc("stress", "dyn/cm", &|_, p| p.stress),
                wc("stress_sem", "dyn/cm", &|_, p| p.stress_sem),
                wc("k_alone", "", &|_, p| p.k_alone),
                wc("k_alone_err", "", &|_, p| p.k_alone_err),
                wc("model", "dyn/cm", &|f, p| f.model(p)),
                wc("k_alpha1", "", &|f, _| f.fit.k),
                wc("k_alpha1_err", "", &|f, _| f.fit.k_err),
                wc("k_alpha1_err_boot", "", &|f, _| f.fit.k_err_boot),
                wc("chi2_dof", "", &|f, _| f.fit.chi2_dof()),
                wc("rho_b", "g/cm^2", &|f, _| f.rho_b),
            ],
        )?;
    }
    Ok(())
}

/// A short line per series for the terminal after the table (K with α = 1, residuals).
pub fn details(fits: &[SeriesFit]) -> String {
    let mut s = String::new();
    for f in fits {
        let worst = f
            .points
            .iter()
            .map(|p| p.residual.abs())
            .fold(0.0f64, f64::max);
        s.push_str(&format!(
            "{}: L = {} cm, μ_w = {}, ΔR = {} cm; χ²/dof = {:.2} (α = 1: {:.2}); largest |residual| {:.1} σ\n",
            f.label,
            num(f.width),
            num(f.wall_friction),
            num(f.radius_half_width),
            f.free.chi2_dof(),
            f.alpha1.chi2_dof(),
            worst
        ));
    }
    s
}

/// The wall-friction mobilisation of each series (module [`crate::mobilisation`]): per height
/// (axis value, seeds pooled), Σ F_t / Σ μ_w F_n over the whole lowering, its second half and
/// the five height bands (bottom → top), the median |F_t|/μ_w F_n, the fraction of contacts at
/// the Coulomb limit and the fraction pushing down.
pub fn mobilisation_text(series: &[crate::mobilisation::SeriesMobilisation]) -> String {
    use crate::mobilisation::Mobilisation;
    use std::collections::BTreeMap;
    let mut s = String::new();
    for m in series {
        s += &format!(
            "wall friction mobilisation, {} ({} points; Σ F_t / Σ μ_w F_n over the side-wall contacts of the lowering, 1 = Janssen's full mobilisation):\n",
            m.label, m.points
        );
        s += &format!(
            "  {:>8}  {:>8}  {:>6}  {:>6}  {:>6}  {:>7}  {:>8}  {:>8}  {}\n",
            "axis",
            "H [cm]",
            "signed",
            "late",
            "|F_t|",
            "median",
            "at limit",
            "downward",
            "bands bottom → top (signed)"
        );
        let mut by_axis: BTreeMap<String, Vec<&crate::mobilisation::PointMobilisation>> =
            BTreeMap::new();
        for (a, p) in &m.per_point {
            by_axis.entry(format!("{a:020.6}")).or_default().push(p);
        }
        let pool = |ps: &[&crate::mobilisation::PointMobilisation],
                    g: &dyn Fn(&crate::mobilisation::PointMobilisation) -> Mobilisation|
         -> f64 {
            // contact-weighted mean of the points' signed figure (each contact weighs the same)
            let (mut num, mut den) = (0.0, 0.0);
            for p in ps {
                let x = g(p);
                if x.signed.is_finite() {
                    num += x.signed * x.contacts as f64;
                    den += x.contacts as f64;
                }
            }
            num / den
        };
        let mean = |ps: &[&crate::mobilisation::PointMobilisation],
                    g: &dyn Fn(&Mobilisation) -> f64| {
            let v: Vec<f64> = ps
                .iter()
                .map(|p| g(&p.all))
                .filter(|x| x.is_finite())
                .collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        for (k, ps) in &by_axis {
            let axis: f64 = k.parse().unwrap_or(f64::NAN);
            let h = ps.iter().map(|p| p.height).sum::<f64>() / ps.len() as f64;
            let bands: Vec<String> = (0..crate::mobilisation::BANDS)
                .map(|b| format!("{:.2}", pool(ps, &|p| p.bands[b])))
                .collect();
            s += &format!(
                "  {:>8}  {:>8.1}  {:>6.3}  {:>6.3}  {:>6.3}  {:>7.3}  {:>7.1} %  {:>6.1} %  {}\n",
                axis,
                h,
                pool(ps, &|p| p.all),
                pool(ps, &|p| p.late),
                mean(ps, &|m| m.absolute),
                mean(ps, &|m| m.median),
                100.0 * mean(ps, &|m| m.at_limit),
                100.0 * mean(ps, &|m| m.downward),
                bands.join(" ")
            );
        }
    }
    s
}
