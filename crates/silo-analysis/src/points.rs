//! The points of a sweep as the analysis sees them: one row per run (sweep point), read from the
//! points' `manifest.json` files or from a `summary.parquet` (docs/outputs.md).

use crate::table;
use crate::{AnalysisError, Result};
use std::path::{Path, PathBuf};

/// Standard gravity when a table does not record it [cm/s²].
const DEFAULT_GRAVITY: f64 = 981.0;

/// One run's headline numbers (CGS).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PointRow {
    /// Experiment name.
    pub experiment: String,
    /// Sweep coordinates, in sweep order (including `seed` when swept).
    pub coords: Vec<(String, f64)>,
    /// Seed of the run.
    pub seed: u64,
    /// Grains.
    pub grains: usize,
    /// Silo width L [cm].
    pub width: f64,
    /// Grain–grain friction μ.
    pub friction: f64,
    /// Grain–wall friction μ_w.
    pub wall_friction: f64,
    /// Mean radius R_ave [cm].
    pub radius_mean: f64,
    /// Radius half-width ΔR [cm].
    pub radius_half_width: f64,
    /// Gravity g [cm/s²].
    pub gravity: f64,
    /// Base stress σ_zz = F_base / L [dyn/cm] (the summary's time mean).
    pub base_stress: f64,
    /// Column height H (upper-envelope mean) [cm].
    pub column_height: f64,
    /// Bulk density ρ_b [g/cm²].
    pub bulk_density: f64,
    /// Total grain mass [g].
    pub mass: f64,
    /// How the run ended.
    pub status: String,
    /// Wall-force samples behind `base_stress` (0: no `wall_forces` probe ran, and
    /// `base_stress` is the instantaneous value at the end, not a time mean).
    #[serde(default = "one")]
    pub base_stress_samples: u64,
    /// Where the row came from (a manifest or a table).
    pub source: String,
    /// The data set it was loaded as (a name per path given to `silo fit`; "" for one path):
    /// runs of different data sets never share a series, since their protocols may differ.
    #[serde(default)]
    pub dataset: String,
}

impl PointRow {
    /// The series this point belongs to: its sweep coordinates other than `seed`, except the
    /// `axis` that is the fit's abscissa (e.g. `grains.count`).
    pub fn series_key(&self, axis: &str) -> Vec<(String, f64)> {
        self.coords
            .iter()
            .filter(|(k, _)| k != "seed" && k != axis)
            .cloned()
            .collect()
    }
    /// The value of sweep coordinate `axis` (e.g. `grains.count`); the grain count when the axis
    /// is not swept.
    pub fn axis_value(&self, axis: &str) -> f64 {
        self.coords
            .iter()
            .find(|(k, _)| k == axis)
            .map(|c| c.1)
            .unwrap_or(self.grains as f64)
    }
    /// The experiment's name as `silo fit` shows it: `dataset/experiment` when several data
    /// sets were given, else the experiment.
    pub fn series_name(&self) -> String {
        if self.dataset.is_empty() {
            self.experiment.clone()
        } else {
            format!("{}/{}", self.dataset, self.experiment)
        }
    }
    /// The point's coordinates other than `seed` (the runs averaged together).
    pub fn point_key(&self) -> Vec<(String, f64)> {
        self.coords
            .iter()
            .filter(|(k, _)| k != "seed")
            .cloned()
            .collect()
    }
}

fn file_err(path: &Path, e: impl std::fmt::Display) -> AnalysisError {
    AnalysisError::File {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The parts of a `manifest.json` the analysis reads (docs/outputs.md), typed: a field the
/// analysis needs that is missing is an error naming it, never a silent 0. Numbers written as
/// `null` (a measurement with no samples) read as NaN.
#[derive(serde::Deserialize)]
struct ManifestView {
    #[serde(default)]
    status: Option<String>,
    plan: PlanView,
    summary: Option<SummaryView>,
}

#[derive(serde::Deserialize)]
struct PlanView {
    name: String,
    seed: u64,
    #[serde(default)]
    point: Vec<(String, f64)>,
    silo: SiloView,
    grains: GrainsView,
    #[serde(default = "default_gravity")]
    gravity: f64,
}

#[derive(serde::Deserialize)]
struct SiloView {
    width: f64,
    wall_friction: f64,
}

#[derive(serde::Deserialize)]
struct GrainsView {
    friction: f64,
    radius_mean: f64,
    radius_half_width: f64,
}

#[derive(serde::Deserialize)]
struct SummaryView {
    grains: usize,
    base_stress: Option<f64>,
    column_height: Option<f64>,
    bulk_density: Option<f64>,
    mass: Option<f64>,
    #[serde(default = "one")]
    base_stress_samples: u64,
    #[serde(default)]
    status: Option<String>,
}

fn default_gravity() -> f64 {
    DEFAULT_GRAVITY
}

/// Reads one point's `manifest.json` (plan + summary).
pub fn from_manifest(path: &Path) -> Result<PointRow> {
    let bytes = std::fs::read(path).map_err(|e| file_err(path, e))?;
    let m: ManifestView = serde_json::from_slice(&bytes).map_err(|e| file_err(path, e))?;
    let Some(s) = m.summary else {
        return Err(file_err(
            path,
            "has no summary yet (the run is still going, or was killed before its first flush): finish it with `silo run DIR --resume`",
        ));
    };
    let nan = |v: Option<f64>| v.unwrap_or(f64::NAN);
    let plan = m.plan;
    Ok(PointRow {
        experiment: plan.name,
        coords: plan.point,
        seed: plan.seed,
        grains: s.grains,
        width: plan.silo.width,
        friction: plan.grains.friction,
        wall_friction: plan.silo.wall_friction,
        radius_mean: plan.grains.radius_mean,
        radius_half_width: plan.grains.radius_half_width,
        gravity: plan.gravity,
        base_stress: nan(s.base_stress),
        column_height: nan(s.column_height),
        bulk_density: nan(s.bulk_density),
        mass: nan(s.mass),
        base_stress_samples: s.base_stress_samples,
        status: m
            .status
            .or(s.status)
            .unwrap_or_else(|| "unknown".to_string()),
        source: path.display().to_string(),
        dataset: String::new(),
    })
}

fn one() -> u64 {
    1
}

/// Reads the rows of a `summary.parquet` (a sweep's, or one merged for several).
pub fn from_summary(path: &Path) -> Result<Vec<PointRow>> {
    let t = table::read(path)?;
    let n = t.rows;
    let exp = t.s("experiment", path)?;
    let point = t.s("point", path)?;
    let status = t.s("status", path)?;
    let col = |name: &str| t.f(name, path);
    let (seed, grains, width) = (col("seed")?, col("grains")?, col("width")?);
    let (mu, muw) = (col("friction")?, col("wall_friction")?);
    let (rm, dr) = (col("radius_mean")?, col("radius_half_width")?);
    let (sz, h, rho, mass) = (
        col("base_stress")?,
        col("column_height")?,
        col("bulk_density")?,
        col("mass")?,
    );
    let gravity = t.num.get("gravity");
    let samples = t.num.get("base_stress_samples");
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        let coords: Vec<(String, f64)> = serde_json::from_str::<Vec<(String, f64)>>(&point[i])
            .map_err(|e| {
                file_err(
                    path,
                    format!("row {i}: `point` is not [[key, value], …]: {e}"),
                )
            })?;
        out.push(PointRow {
            experiment: exp[i].clone(),
            coords,
            seed: seed[i] as u64,
            grains: grains[i] as usize,
            width: width[i],
            friction: mu[i],
            wall_friction: muw[i],
            radius_mean: rm[i],
            radius_half_width: dr[i],
            gravity: gravity
                .map(|g| g[i])
                .filter(|g| g.is_finite())
                .unwrap_or(DEFAULT_GRAVITY),
            base_stress: sz[i],
            column_height: h[i],
            bulk_density: rho[i],
            mass: mass[i],
            base_stress_samples: samples.map_or(1, |v| v[i] as u64),
            status: status[i].clone(),
            source: format!("{} row {i}", path.display()),
            dataset: String::new(),
        });
    }
    Ok(out)
}

/// Finds the point manifests under `dir` (the folder itself, its `point_*` folders, or the
/// experiments below it), sorted.
fn manifests(dir: &Path, depth: usize) -> Vec<PathBuf> {
    let own = dir.join("manifest.json");
    if own.is_file() {
        return vec![own];
    }
    if depth == 0 {
        return vec![];
    }
    let mut subs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| {
            r.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_dir())
                .collect()
        })
        .unwrap_or_default();
    subs.sort();
    subs.iter().flat_map(|d| manifests(d, depth - 1)).collect()
}

/// Every point under `path`: a results folder (an experiment's, one point's, or a folder of
/// experiments), or a `summary.parquet` file. Point manifests win over a summary table in the
/// same folder (they are written by each point as it ends). Rows whose run did not complete are
/// returned too; [`completed`] filters them.
pub fn load(path: &Path) -> Result<Vec<PointRow>> {
    if path.is_file() {
        return from_summary(path);
    }
    if !path.is_dir() {
        return Err(file_err(path, "no such file or folder"));
    }
    let found = manifests(path, 2);
    if !found.is_empty() {
        return found.iter().map(|m| from_manifest(m)).collect();
    }
    let summary = path.join("summary.parquet");
    if summary.is_file() {
        return from_summary(&summary);
    }
    Err(file_err(
        path,
        "holds no silo results (no manifest.json in it or its point_* folders, no summary.parquet): give the folder `silo run` printed after `results:`",
    ))
}

/// [`load`] of each path; when there are several, each path's name (its file stem) becomes its
/// rows' data set, so runs of different paths never share a series (their protocols may differ).
pub fn load_sets<P: AsRef<Path>>(paths: &[P]) -> Result<Vec<PointRow>> {
    let mut rows = Vec::new();
    for p in paths {
        let p = p.as_ref();
        let mut r = load(p)?;
        if paths.len() > 1 {
            let name = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            for row in &mut r {
                row.dataset = name.clone();
            }
        }
        rows.extend(r);
    }
    Ok(rows)
}

/// The rows that completed, and a note per row left out.
pub fn completed(rows: Vec<PointRow>) -> (Vec<PointRow>, Vec<String>) {
    let mut notes = Vec::new();
    let mut keep = Vec::new();
    for r in rows {
        if r.status == "completed" && r.base_stress_samples == 0 {
            notes.push(format!(
                "left out {}: no wall_forces samples, so its σ_zz is one instantaneous value, not a time mean (add `probe wall_forces every N steps` to its last stage)",
                r.source
            ));
        } else if r.status == "completed"
            && r.base_stress.is_finite()
            && r.column_height.is_finite()
        {
            keep.push(r);
        } else {
            notes.push(format!("left out {} (status: {})", r.source, r.status));
        }
    }
    (keep, notes)
}
