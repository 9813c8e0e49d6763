//! The modified Janssen fit of the paper (§IV, Table I): per series, σ_zz at the base against the
//! column height H, averaged over seeds, fitted to
//!
//! σ_zz(H) = α ρ_b g λ (1 − e^{−H/λ}),  λ = L / (2 μ_w K)
//!
//! with K and α free (and, as in fig. 6, with α = 1 fixed), by weighted least squares
//! (Levenberg–Marquardt, weights 1/sem²). Parameter errors: the covariance (JᵀJ)⁻¹ scaled by
//! χ²/dof when that exceeds 1 (the Particle Data Group's convention: a fit whose points scatter
//! more than their errors say widens its errors; one that scatters less keeps them), and a
//! bootstrap over seeds. For μ_w = 0 the law is hydrostatic, σ_zz = α ρ_b g H,
//! and only α is fitted.

use crate::points::PointRow;
use crate::{AnalysisError, Result};
use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use rand::RngExt;
use rand::SeedableRng;
use std::collections::BTreeMap;

/// Which bulk density enters the law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum RhoB {
    /// The mean ρ_b of all runs of the series (the paper's choice).
    Mean,
    /// Each height's own mean ρ_b.
    PerPoint,
}

/// How to fit.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// The sweep axis that sets the height (default `grains.count`); points differing only in
    /// it and in `seed` form one series.
    pub axis: String,
    /// Bulk density in the law.
    pub rho_b: RhoB,
    /// Bootstrap replicates (0: none).
    pub bootstrap: usize,
    /// Seed of the bootstrap's random draws (ChaCha8: the same everywhere).
    pub bootstrap_seed: u64,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            axis: "grains.count".into(),
            rho_b: RhoB::Mean,
            bootstrap: 1000,
            bootstrap_seed: 2018,
        }
    }
}

/// One height of a series: the seed average of its runs.
#[derive(Debug, Clone, serde::Serialize)]
pub struct HeightPoint {
    /// Value of the axis (e.g. the grain count).
    pub axis_value: f64,
    /// Runs (seeds) averaged.
    pub runs: usize,
    /// Mean column height H and its standard error [cm].
    pub height: f64,
    /// Standard error of H [cm].
    pub height_sem: f64,
    /// Mean σ_zz [dyn/cm].
    pub stress: f64,
    /// Standard error of σ_zz over seeds [dyn/cm].
    pub stress_sem: f64,
    /// Mean ρ_b [g/cm²].
    pub rho_b: f64,
    /// The free fit's σ_zz at this H [dyn/cm].
    pub model: f64,
    /// (σ − model)/sem.
    pub residual: f64,
    /// The α = 1 fit's σ_zz at this H [dyn/cm].
    pub model_alpha1: f64,
    /// The seeds.
    pub seeds: Vec<u64>,
    /// Per-run (seed, H, σ_zz, ρ_b).
    #[serde(skip)]
    pub samples: Vec<(u64, f64, f64, f64)>,
}

/// Fitted parameters with their errors.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Params {
    /// Janssen's K (NaN when undetermined: μ_w = 0).
    pub k: f64,
    /// Its error from the covariance, scaled by χ²/dof when χ²/dof > 1 ([`error_scale`]).
    pub k_err: f64,
    /// Its error from the bootstrap over seeds (NaN without bootstrap).
    pub k_err_boot: f64,
    /// α.
    pub alpha: f64,
    /// Its error (0 when fixed).
    pub alpha_err: f64,
    /// Its bootstrap error.
    pub alpha_err_boot: f64,
    /// χ² of the weighted residuals.
    pub chi2: f64,
    /// Degrees of freedom.
    pub dof: usize,
}

impl Params {
    /// χ²/dof.
    pub fn chi2_dof(&self) -> f64 {
        self.chi2 / self.dof as f64
    }
}

/// The fit of one series.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeriesFit {
    /// Experiment.
    pub experiment: String,
    /// The sweep coordinates that define the series (all but the axis and `seed`).
    pub key: Vec<(String, f64)>,
    /// A label, e.g. `grains.friction = 0.6`.
    pub label: String,
    /// L [cm].
    pub width: f64,
    /// μ_w.
    pub wall_friction: f64,
    /// μ.
    pub friction: f64,
    /// R_ave [cm].
    pub radius_mean: f64,
    /// ΔR [cm].
    pub radius_half_width: f64,
    /// g [cm/s²].
    pub gravity: f64,
    /// ρ_b: mean over all runs of the series [g/cm²].
    pub rho_b: f64,
    /// Its standard error over runs.
    pub rho_b_sem: f64,
    /// Which ρ_b the law used.
    pub rho_b_mode: RhoB,
    /// Distinct seeds.
    pub seeds: usize,
    /// Runs.
    pub runs: usize,
    /// K and α free.
    pub free: Params,
    /// α = 1 fixed (fig. 6).
    pub alpha1: Params,
    /// The heights, with model values and residuals.
    pub points: Vec<HeightPoint>,
}

/// σ_zz of the law at height `h` [dyn/cm]; `k` ≤ 0 or μ_w = 0 gives the hydrostatic α ρ g H.
pub fn janssen(h: f64, k: f64, alpha: f64, rho: f64, g: f64, width: f64, mu_w: f64) -> f64 {
    let x = 2.0 * mu_w * k * h / width; // H/λ
    if !(x > 1e-12) {
        return alpha * rho * g * h;
    }
    alpha * rho * g * h * (-(-x).exp_m1() / x)
}

/// The weighted least-squares problem; parameters (ln K, α) or (ln K) with α fixed, or (α)
/// alone when hydrostatic.
struct Problem<'a> {
    h: &'a [f64],
    y: &'a [f64],
    s: &'a [f64],
    rho: &'a [f64],
    /// Silo width per point [cm].
    w: &'a [f64],
    g: f64,
    mu_w: f64,
    /// Some(α) when α is fixed.
    alpha_fixed: Option<f64>,
    p: DVector<f64>,
}

impl Problem<'_> {
    fn hydrostatic(&self) -> bool {
        !(self.mu_w > 0.0)
    }
    /// (K, α) of the parameter vector.
    fn ka(&self) -> (f64, f64) {
        if self.hydrostatic() {
            (0.0, self.p[0])
        } else {
            (
                self.p[0].exp(),
                self.alpha_fixed.unwrap_or_else(|| self.p[1]),
            )
        }
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;
    fn set_params(&mut self, x: &DVector<f64>) {
        self.p.copy_from(x);
    }
    fn params(&self) -> DVector<f64> {
        self.p.clone()
    }
    fn residuals(&self) -> Option<DVector<f64>> {
        let (k, a) = self.ka();
        let r = DVector::from_iterator(
            self.h.len(),
            (0..self.h.len()).map(|i| {
                (self.y[i] - janssen(self.h[i], k, a, self.rho[i], self.g, self.w[i], self.mu_w))
                    / self.s[i]
            }),
        );
        r.iter().all(|v| v.is_finite()).then_some(r)
    }
    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let (k, a) = self.ka();
        let n = self.p.len();
        let mut j = DMatrix::zeros(self.h.len(), n);
        for i in 0..self.h.len() {
            let (h, rho) = (self.h[i], self.rho[i]);
            let width = self.w[i];
            let base = janssen(h, k, 1.0, rho, self.g, width, self.mu_w); // σ/α
            if self.hydrostatic() {
                j[(i, 0)] = -base / self.s[i];
                continue;
            }
            // ∂σ/∂ln K = K ∂σ/∂K = −α ρ g λ [(1 − e^{−x}) − x e^{−x}], x = H/λ.
            let x = 2.0 * self.mu_w * k * h / width;
            let lambda = width / (2.0 * self.mu_w * k);
            let d_lnk = -a * rho * self.g * lambda * (-(-x).exp_m1() - x * (-x).exp());
            j[(i, 0)] = -d_lnk / self.s[i];
            if self.alpha_fixed.is_none() {
                j[(i, 1)] = -base / self.s[i];
            }
        }
        j.iter().all(|v| v.is_finite()).then_some(j)
    }
}

/// Data of one fit: heights, stresses, weights, densities.
struct Data {
    h: Vec<f64>,
    y: Vec<f64>,
    s: Vec<f64>,
    rho: Vec<f64>,
    /// Width per point when the points differ in it (fig. 6); else the series' width.
    w: Option<Vec<f64>>,
}

/// Minimises from a few starting K and returns (K, α, χ², J at the optimum).
fn solve(
    d: &Data,
    g: f64,
    width: f64,
    mu_w: f64,
    alpha_fixed: Option<f64>,
) -> Option<(f64, f64, f64, DMatrix<f64>)> {
    let starts: &[f64] = if mu_w > 0.0 {
        &[0.05, 0.2, 0.5, 1.0, 3.0]
    } else {
        &[1.0]
    };
    let mut best: Option<(f64, f64, f64, DMatrix<f64>)> = None;
    let wv: Vec<f64> = d.w.clone().unwrap_or_else(|| vec![width; d.h.len()]);
    for &k0 in starts {
        let p = if !(mu_w > 0.0) {
            DVector::from_vec(vec![1.0])
        } else if alpha_fixed.is_some() {
            DVector::from_vec(vec![k0.ln()])
        } else {
            DVector::from_vec(vec![k0.ln(), 1.0])
        };
        let prob = Problem {
            h: &d.h,
            y: &d.y,
            s: &d.s,
            rho: &d.rho,
            w: &wv,
            g,
            mu_w,
            alpha_fixed,
            p,
        };
        let (prob, report) = LevenbergMarquardt::new().minimize(prob);
        if !report.termination.was_successful() {
            continue;
        }
        let (Some(r), Some(j)) = (prob.residuals(), prob.jacobian()) else {
            continue;
        };
        let chi2 = r.norm_squared();
        let (k, a) = prob.ka();
        if chi2.is_finite() && best.as_ref().is_none_or(|b| chi2 < b.2) {
            best = Some((k, a, chi2, j));
        }
    }
    best
}

/// The factor the covariance is multiplied by: χ²/dof when it exceeds 1, else 1 (PDG, Review of
/// Particle Physics, "Statistics", §40.2: errors are scaled up by √(χ²/dof) when the fit is
/// worse than its weights say, never down). Scaling a χ²/dof of 0.13 down would shrink an error
/// by 2.8× on the strength of a handful of residuals.
pub fn error_scale(chi2: f64, dof: usize) -> f64 {
    let r = chi2 / dof as f64;
    if r > 1.0 { r } else { 1.0 }
}

/// Fits one set of heights; errors from the covariance scaled by max(1, χ²/dof).
fn fit_once(
    d: &Data,
    g: f64,
    width: f64,
    mu_w: f64,
    alpha_fixed: Option<f64>,
    label: &str,
) -> Result<Params> {
    let (k, a, chi2, j) = solve(d, g, width, mu_w, alpha_fixed).ok_or_else(|| {
        AnalysisError::Data(format!(
            "series {label}: the Janssen fit did not converge (from K = 0.05…3): check the data in fit.json, or that σ_zz grows with H"
        ))
    })?;
    let npar = j.ncols();
    let dof = d.h.len().saturating_sub(npar);
    if dof == 0 {
        return Err(AnalysisError::Data(format!(
            "series {label}: {} heights for {npar} parameters leave no degree of freedom: sweep at least {} values of the height axis",
            d.h.len(),
            npar + 1
        )));
    }
    let cov = (j.transpose() * &j)
        .try_inverse()
        .ok_or_else(|| AnalysisError::Data(format!("series {label}: the fit's normal matrix is singular (K and α cannot be told apart with these heights: add taller columns)")))?
        * error_scale(chi2, dof);
    let hydro = !(mu_w > 0.0);
    let (k_err, alpha_err) = if hydro {
        (f64::NAN, cov[(0, 0)].sqrt())
    } else if alpha_fixed.is_some() {
        (k * cov[(0, 0)].sqrt(), 0.0)
    } else {
        (k * cov[(0, 0)].sqrt(), cov[(1, 1)].sqrt())
    };
    Ok(Params {
        k: if hydro { f64::NAN } else { k },
        k_err,
        k_err_boot: f64::NAN,
        alpha: a,
        alpha_err,
        alpha_err_boot: f64::NAN,
        chi2,
        dof,
    })
}

fn mean_sem(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

fn fmt_key(key: &[(String, f64)]) -> String {
    key.iter()
        .map(|(k, v)| format!("{k} = {}", crate::fit::num(*v)))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A number as a person writes it (0.6, 1000, 1.5e-6).
pub fn num(v: f64) -> String {
    if v == v.trunc() && v.abs() < 1e9 {
        format!("{v:.0}")
    } else if (1e-3..1e6).contains(&v.abs()) {
        let s = format!("{v:.6}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:e}")
    }
}

/// Data for the law from heights (ρ_b per point or the series mean).
fn data_of(points: &[(f64, f64, f64, f64)], rho_mean: f64, mode: RhoB) -> Data {
    Data {
        h: points.iter().map(|p| p.0).collect(),
        y: points.iter().map(|p| p.1).collect(),
        s: points.iter().map(|p| p.2).collect(),
        rho: points
            .iter()
            .map(|p| if mode == RhoB::Mean { rho_mean } else { p.3 })
            .collect(),
        w: None,
    }
}

/// One width of a fixed-weight-per-width series (fig. 6): seed means at that L.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WidthPoint {
    /// L [cm].
    pub width: f64,
    /// Runs.
    pub runs: usize,
    /// Mean H and its standard error [cm].
    pub height: f64,
    /// Standard error of H [cm].
    pub height_sem: f64,
    /// Mean σ_zz and its standard error [dyn/cm].
    pub stress: f64,
    /// Standard error of σ_zz [dyn/cm].
    pub stress_sem: f64,
    /// K of this width alone: the α = 1 law inverted at (L, H, σ_zz) with the series' ρ_b —
    /// one K for every width when the law holds over L. NaN where σ_zz is at or above the
    /// hydrostatic ρ_b g H (no K > 0 gives it).
    pub k_alone: f64,
    /// Its error from σ_zz's standard error alone (half the change of K over σ_zz ± sem; NaN
    /// where either end has no K).
    pub k_alone_err: f64,
}

/// K of the α = 1 law σ_zz = ρ g λ (1 − e^{−H/λ}), λ = L/(2 μ_w K), that gives `stress` at
/// height `h` and width `width` (σ_zz falls monotonically with K, so bisection on ln K);
/// NaN where no K in 1e-6 … 1e6 gives it (at or above hydrostatic, or μ_w = 0).
pub fn k_of_stress(stress: f64, h: f64, rho: f64, g: f64, width: f64, mu_w: f64) -> f64 {
    let f = |k: f64| janssen(h, k, 1.0, rho, g, width, mu_w) - stress;
    let (mut lo, mut hi) = (1e-6f64.ln(), 1e6f64.ln());
    if !(mu_w > 0.0) || !(f(lo.exp()) > 0.0) || !(f(hi.exp()) < 0.0) {
        return f64::NAN;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid.exp()) > 0.0 {
            lo = mid
        } else {
            hi = mid
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// The fig. 6 fit: σ_zz against L for columns of about the same height, Janssen's law with
/// α = 1 at each L's own mean height H (the paper used the mean over all, 98.7 cm) and the series'
/// mean ρ_b; K free. Returns the points (sorted by L), K and its error, χ²/dof.
pub fn fit_over_width(rows: &[PointRow]) -> Result<(Vec<WidthPoint>, Params, f64)> {
    let mut by_w: BTreeMap<String, Vec<&PointRow>> = BTreeMap::new();
    for r in rows {
        by_w.entry(format!("{:020.6}", r.width))
            .or_default()
            .push(r);
    }
    let mut pts = Vec::new();
    for g in by_w.values().filter(|g| g.len() >= 2) {
        let (h, hs) = mean_sem(&g.iter().map(|r| r.column_height).collect::<Vec<_>>());
        let (s, ss) = mean_sem(&g.iter().map(|r| r.base_stress).collect::<Vec<_>>());
        pts.push(WidthPoint {
            width: g[0].width,
            runs: g.len(),
            height: h,
            height_sem: hs,
            stress: s,
            stress_sem: ss,
            k_alone: f64::NAN,
            k_alone_err: f64::NAN,
        });
    }
    if pts.len() < 2 {
        return Err(AnalysisError::Data(format!(
            "the fixed-weight fit needs at least 2 widths with ≥ 2 seeds each, found {}: sweep `silo.width` (examples/paper/fixed_wl.silo)",
            pts.len()
        )));
    }
    if let Some(p) = pts.iter().find(|p| !(p.stress_sem > 0.0)) {
        return Err(AnalysisError::Data(format!(
            "the runs at L = {} cm have identical σ_zz: are they the same seed?",
            num(p.width)
        )));
    }
    let first = rows[0].clone();
    let rho = rows.iter().map(|r| r.bulk_density).sum::<f64>() / rows.len() as f64;
    let d = Data {
        h: pts.iter().map(|p| p.height).collect(),
        y: pts.iter().map(|p| p.stress).collect(),
        s: pts.iter().map(|p| p.stress_sem).collect(),
        rho: vec![rho; pts.len()],
        w: Some(pts.iter().map(|p| p.width).collect()),
    };
    let p = fit_once(
        &d,
        first.gravity,
        first.width,
        first.wall_friction,
        Some(1.0),
        "fixed weight per width",
    )?;
    for q in &mut pts {
        let k = |s: f64| {
            k_of_stress(
                s,
                q.height,
                rho,
                first.gravity,
                q.width,
                first.wall_friction,
            )
        };
        q.k_alone = k(q.stress);
        q.k_alone_err = 0.5 * (k(q.stress - q.stress_sem) - k(q.stress + q.stress_sem));
    }
    Ok((pts, p, rho))
}

/// The fit of a sweep over the silo width with one column per width (fig. 6,
/// `examples/paper/fixed_wl.silo`): Janssen's law with α = 1 over L, each L at its own mean H.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WidthFit {
    /// Experiment (with the data set's name when several were given).
    pub experiment: String,
    /// The sweep coordinates the runs share (all but `silo.width`, the axis and `seed`).
    pub key: Vec<(String, f64)>,
    /// A label, e.g. `paper_fixed_wl: μ = 0.6`.
    pub label: String,
    /// μ.
    pub friction: f64,
    /// μ_w.
    pub wall_friction: f64,
    /// R_ave [cm].
    pub radius_mean: f64,
    /// ΔR [cm].
    pub radius_half_width: f64,
    /// g [cm/s²].
    pub gravity: f64,
    /// ρ_b: mean over all runs [g/cm²] (the law's, at every width).
    pub rho_b: f64,
    /// Mean column height over the widths [cm] (the paper quotes 98.7 cm).
    pub mean_height: f64,
    /// Distinct seeds.
    pub seeds: usize,
    /// Runs.
    pub runs: usize,
    /// K with α = 1 (alpha = 1, alpha_err = 0), errors from the covariance × max(1, χ²/dof) and from
    /// the bootstrap over seeds.
    pub fit: Params,
    /// Per width: seed means, sorted by L.
    pub points: Vec<WidthPoint>,
}

impl WidthFit {
    /// The fitted law (α = 1) at a width's L and mean H [dyn/cm].
    pub fn model(&self, p: &WidthPoint) -> f64 {
        janssen(
            p.height,
            self.fit.k,
            1.0,
            self.rho_b,
            self.gravity,
            p.width,
            self.wall_friction,
        )
    }
}

/// The coordinates the runs of one width sweep share: the series key without `silo.width`.
fn width_sweep_key(r: &PointRow, axis: &str) -> Vec<(String, f64)> {
    r.series_key(axis)
        .into_iter()
        .filter(|(k, _)| k != "silo.width")
        .collect()
}

/// Splits the runs into sweeps over the width with one column height per width (fig. 6) and
/// the rest. A group is the runs of one data set and experiment that share every sweep
/// coordinate but `silo.width`, `axis` and `seed`; it is a width sweep when it spans ≥ 2
/// widths and every width has a single grain count (so a Table I series per width, which needs
/// ≥ 3 heights, is impossible). Groups whose widths each sweep the height stay in the rest.
pub fn width_sweeps(rows: &[PointRow], axis: &str) -> (Vec<Vec<PointRow>>, Vec<PointRow>) {
    let mut groups: BTreeMap<(String, String, String), Vec<&PointRow>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((
                r.dataset.clone(),
                r.experiment.clone(),
                serde_json::to_string(&width_sweep_key(r, axis)).unwrap_or_default(),
            ))
            .or_default()
            .push(r);
    }
    let (mut sweeps, mut rest) = (Vec::new(), Vec::new());
    for g in groups.into_values() {
        let mut counts: BTreeMap<u64, std::collections::BTreeSet<usize>> = BTreeMap::new();
        for r in &g {
            counts
                .entry(r.width.to_bits())
                .or_default()
                .insert(r.grains);
        }
        if counts.len() >= 2 && counts.values().all(|c| c.len() == 1) {
            sweeps.push(g.into_iter().cloned().collect());
        } else {
            rest.extend(g.into_iter().cloned());
        }
    }
    (sweeps, rest)
}

/// Fits one width sweep (from `width_sweeps`): `fit_over_width`, plus a bootstrap over seeds
/// (seeds drawn with replacement, each width averaged over the drawn seeds' runs, weights
/// fixed), as for the height series.
pub fn fit_width_sweep(rows: &[PointRow], opt: &FitOptions) -> Result<WidthFit> {
    let first = rows
        .first()
        .ok_or_else(|| AnalysisError::Data("an empty width sweep".into()))?;
    let experiment = first.series_name();
    let key = width_sweep_key(first, &opt.axis);
    let label = if key.is_empty() {
        format!("{experiment}: μ = {}", num(first.friction))
    } else {
        format!("{experiment}: {}", fmt_key(&key))
    };
    if !(first.wall_friction > 0.0) {
        return Err(AnalysisError::Data(format!(
            "width sweep {label}: μ_w = 0, so the law is hydrostatic and K is undetermined"
        )));
    }
    let (pts, mut fit, rho) = fit_over_width(rows)
        .map_err(|e| AnalysisError::Data(format!("width sweep {label}: {e}")))?;
    let (g, mu_w) = (first.gravity, first.wall_friction);
    let mut seeds: Vec<u64> = rows.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    if opt.bootstrap > 0 && seeds.len() >= 2 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opt.bootstrap_seed);
        let mut ks = Vec::new();
        for _ in 0..opt.bootstrap {
            let draw: Vec<u64> = (0..seeds.len())
                .map(|_| seeds[rng.random_range(0..seeds.len())])
                .collect();
            let (mut h, mut y, mut s, mut w, mut rho_all) =
                (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
            for p in &pts {
                let (mut hs, mut ss) = (Vec::new(), Vec::new());
                for sd in &draw {
                    for r in rows.iter().filter(|r| r.seed == *sd && r.width == p.width) {
                        hs.push(r.column_height);
                        ss.push(r.base_stress);
                        rho_all.push(r.bulk_density);
                    }
                }
                if hs.is_empty() {
                    continue;
                }
                h.push(hs.iter().sum::<f64>() / hs.len() as f64);
                y.push(ss.iter().sum::<f64>() / ss.len() as f64);
                s.push(p.stress_sem);
                w.push(p.width);
            }
            if h.len() < 2 {
                continue;
            }
            let rm = rho_all.iter().sum::<f64>() / rho_all.len() as f64;
            let d = Data {
                rho: vec![rm; h.len()],
                h,
                y,
                s,
                w: Some(w),
            };
            if let Some((k, _, _, _)) = solve(&d, g, first.width, mu_w, Some(1.0)) {
                ks.push(k);
            }
        }
        if ks.len() >= 2 {
            fit.k_err_boot = mean_sem(&ks).1 * (ks.len() as f64).sqrt();
        }
    }
    let mean_height = pts.iter().map(|p| p.height).sum::<f64>() / pts.len() as f64;
    Ok(WidthFit {
        experiment,
        key,
        label,
        friction: first.friction,
        wall_friction: mu_w,
        radius_mean: first.radius_mean,
        radius_half_width: first.radius_half_width,
        gravity: g,
        rho_b: rho,
        mean_height,
        seeds: seeds.len(),
        runs: rows.len(),
        fit,
        points: pts,
    })
}

/// Groups completed runs into series and fits each. Returns the fits and, per series that
/// could not be fitted, the reason (the other series are still fitted).
pub fn fit_all(rows: &[PointRow], opt: &FitOptions) -> (Vec<SeriesFit>, Vec<String>) {
    let mut series: BTreeMap<(String, String, String), Vec<&PointRow>> = BTreeMap::new();
    for r in rows {
        let key = serde_json::to_string(&r.series_key(&opt.axis)).unwrap_or_default();
        series
            .entry((r.dataset.clone(), r.experiment.clone(), key))
            .or_default()
            .push(r);
    }
    let mut fits = Vec::new();
    let mut errors = Vec::new();
    for runs in series.into_values() {
        match fit_series(&runs[0].series_name(), &runs, opt) {
            Ok(f) => fits.push(f),
            Err(e) => errors.push(e.to_string()),
        }
    }
    // In the order of the series' coordinates (numerically).
    fits.sort_by(|a, b| {
        a.experiment.cmp(&b.experiment).then_with(|| {
            let x: Vec<f64> = a.key.iter().map(|k| k.1).collect();
            let y: Vec<f64> = b.key.iter().map(|k| k.1).collect();
            x.partial_cmp(&y).unwrap_or(std::cmp::Ordering::Equal)
        })
    });
    (fits, errors)
}

/// Fits one series (runs that share everything but the axis and the seed).
pub fn fit_series(experiment: &str, runs: &[&PointRow], opt: &FitOptions) -> Result<SeriesFit> {
    let first = runs
        .first()
        .ok_or_else(|| AnalysisError::Data("an empty series".into()))?;
    let key = first.series_key(&opt.axis);
    let label = if key.is_empty() {
        format!(
            "{experiment}: L = {} cm, μ_w = {}, R = {} ± {} cm",
            num(first.width),
            num(first.wall_friction),
            num(first.radius_mean),
            num(first.radius_half_width)
        )
    } else {
        format!("{experiment}: {}", fmt_key(&key))
    };
    for r in runs {
        if r.width != first.width
            || r.wall_friction != first.wall_friction
            || r.gravity != first.gravity
        {
            return Err(AnalysisError::Data(format!(
                "series {label}: its runs differ in L, μ_w or g although their sweep coordinates agree ({} vs {}): fit them separately",
                first.source, r.source
            )));
        }
    }
    // Heights: group by the axis value (or by the whole point when the axis is not swept).
    let mut by_height: BTreeMap<String, Vec<&PointRow>> = BTreeMap::new();
    for r in runs {
        let hk = serde_json::to_string(&r.point_key()).unwrap_or_default();
        by_height.entry(hk).or_default().push(r);
    }
    let mut points = Vec::new();
    let mut single = 0;
    for group in by_height.values() {
        if group.len() < 2 {
            single += 1;
            continue;
        }
        let hs: Vec<f64> = group.iter().map(|r| r.column_height).collect();
        let ss: Vec<f64> = group.iter().map(|r| r.base_stress).collect();
        let rs: Vec<f64> = group.iter().map(|r| r.bulk_density).collect();
        let (h, h_sem) = mean_sem(&hs);
        let (s, s_sem) = mean_sem(&ss);
        let axis_value = group[0]
            .coords
            .iter()
            .find(|(k, _)| *k == opt.axis)
            .map(|c| c.1)
            .unwrap_or(group[0].grains as f64);
        points.push(HeightPoint {
            axis_value,
            runs: group.len(),
            height: h,
            height_sem: h_sem,
            stress: s,
            stress_sem: s_sem,
            rho_b: rs.iter().sum::<f64>() / rs.len() as f64,
            model: f64::NAN,
            residual: f64::NAN,
            model_alpha1: f64::NAN,
            seeds: group.iter().map(|r| r.seed).collect(),
            samples: group
                .iter()
                .map(|r| (r.seed, r.column_height, r.base_stress, r.bulk_density))
                .collect(),
        });
    }
    points.sort_by(|a, b| a.height.total_cmp(&b.height));
    if points.is_empty() && single > 0 {
        return Err(AnalysisError::Data(format!(
            "series {label}: every height has a single seed, so σ_zz has no standard error to weight the fit: run several seeds per point (e.g. --set seed=1..=4)"
        )));
    }
    if points.len() < 3 {
        return Err(AnalysisError::Data(format!(
            "series {label}: {} height{} with ≥ 2 seeds; the Janssen fit needs at least 3 (sweep `{}` over ≥ 3 values, e.g. --set '{}=[500, 1000, 2000, 4000]')",
            points.len(),
            if points.len() == 1 { "" } else { "s" },
            opt.axis,
            opt.axis
        )));
    }
    if let Some(p) = points.iter().find(|p| !(p.stress_sem > 0.0)) {
        return Err(AnalysisError::Data(format!(
            "series {label}: the {} runs at H = {:.2} cm have identical σ_zz (standard error 0): are they the same seed?",
            p.runs, p.height
        )));
    }
    let all_rho: Vec<f64> = runs.iter().map(|r| r.bulk_density).collect();
    let (rho_b, rho_b_sem) = mean_sem(&all_rho);
    let (g, width, mu_w) = (first.gravity, first.width, first.wall_friction);
    let tuples: Vec<(f64, f64, f64, f64)> = points
        .iter()
        .map(|p| (p.height, p.stress, p.stress_sem, p.rho_b))
        .collect();
    let d = data_of(&tuples, rho_b, opt.rho_b);
    let mut free = fit_once(&d, g, width, mu_w, None, &label)?;
    let mut alpha1 = if mu_w > 0.0 {
        fit_once(&d, g, width, mu_w, Some(1.0), &label)?
    } else {
        Params {
            alpha: 1.0,
            alpha_err: 0.0,
            k: f64::NAN,
            k_err: f64::NAN,
            k_err_boot: f64::NAN,
            alpha_err_boot: f64::NAN,
            chi2: f64::NAN,
            dof: 0,
        }
    };
    // Bootstrap over seeds: draw the series' seeds with replacement; each height averages the
    // runs of the drawn seeds (weights fixed to the data's standard errors).
    if opt.bootstrap > 0 {
        let mut seeds: Vec<u64> = runs.iter().map(|r| r.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(opt.bootstrap_seed);
        let (mut ks, mut als, mut k1s) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..opt.bootstrap {
            let draw: Vec<u64> = (0..seeds.len())
                .map(|_| seeds[rng.random_range(0..seeds.len())])
                .collect();
            let mut tup = Vec::new();
            let mut rho_all = Vec::new();
            for (p, t) in points.iter().zip(&tuples) {
                let mut hs = Vec::new();
                let mut ss = Vec::new();
                let mut rs = Vec::new();
                for sd in &draw {
                    for smp in p.samples.iter().filter(|s| s.0 == *sd) {
                        hs.push(smp.1);
                        ss.push(smp.2);
                        rs.push(smp.3);
                    }
                }
                if hs.is_empty() {
                    continue;
                }
                let n = hs.len() as f64;
                rho_all.extend(&rs);
                tup.push((
                    hs.iter().sum::<f64>() / n,
                    ss.iter().sum::<f64>() / n,
                    t.2,
                    rs.iter().sum::<f64>() / n,
                ));
            }
            if tup.len() < 3 {
                continue;
            }
            let rho_mean = rho_all.iter().sum::<f64>() / rho_all.len() as f64;
            let bd = data_of(&tup, rho_mean, opt.rho_b);
            if let Some((k, a, _, _)) = solve(&bd, g, width, mu_w, None) {
                ks.push(k);
                als.push(a);
            }
            if mu_w > 0.0
                && let Some((k, _, _, _)) = solve(&bd, g, width, mu_w, Some(1.0))
            {
                k1s.push(k);
            }
        }
        let sd = |v: &[f64]| {
            if v.len() < 2 {
                f64::NAN
            } else {
                mean_sem(v).1 * (v.len() as f64).sqrt()
            }
        };
        if mu_w > 0.0 {
            free.k_err_boot = sd(&ks);
            alpha1.k_err_boot = sd(&k1s);
        }
        free.alpha_err_boot = sd(&als);
    }
    for (p, t) in points.iter_mut().zip(&tuples) {
        let rho = if opt.rho_b == RhoB::Mean { rho_b } else { t.3 };
        let kf = if free.k.is_nan() { 0.0 } else { free.k };
        p.model = janssen(p.height, kf, free.alpha, rho, g, width, mu_w);
        p.residual = (p.stress - p.model) / p.stress_sem;
        let k1 = if alpha1.k.is_nan() { 0.0 } else { alpha1.k };
        p.model_alpha1 = janssen(p.height, k1, 1.0, rho, g, width, mu_w);
    }
    let mut distinct: Vec<u64> = runs.iter().map(|r| r.seed).collect();
    distinct.sort_unstable();
    distinct.dedup();
    Ok(SeriesFit {
        experiment: experiment.to_string(),
        key,
        label,
        width,
        wall_friction: mu_w,
        friction: first.friction,
        radius_mean: first.radius_mean,
        radius_half_width: first.radius_half_width,
        gravity: g,
        rho_b,
        rho_b_sem,
        rho_b_mode: opt.rho_b,
        seeds: distinct.len(),
        runs: runs.len(),
        free,
        alpha1,
        points,
    })
}
