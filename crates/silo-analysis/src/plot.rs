//! `silo plot`: the paper's figures from a sweep's tables, one function per figure, each
//! reading only documented tables (docs/outputs.md) and saying which probe to add when its
//! table is missing.

use crate::chart::{self, CellMap, Format, Series, Style, Xy};
use crate::fit::{FitOptions, fit_all, janssen, num};
use crate::points::{self, PointRow};
use crate::table;
use crate::{AnalysisError, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Figures `silo plot` draws (the paper's numbers).
pub const FIGURES: &[(u32, &str)] = &[
    (1, "force chains of a snapshot (probe snapshot)"),
    (
        2,
        "base and wall forces vs time during lowering, zoom on the largest avalanche (probe wall_forces)",
    ),
    (
        3,
        "σ_zz at the base vs column height per series, with the Janssen fits (μ series; also figs. 4, 11)",
    ),
    (5, "σ_zz/L vs z/L per series (width series)"),
    (
        6,
        "σ_zz vs L at fixed weight per width, the α = 1 fit, column heights inset (fixed_wl.silo)",
    ),
    (
        7,
        "wall normal and tangential stress vs height (probe wall_profile; also fig. 12)",
    ),
    (
        8,
        "internal normal and tangential stress maps (probe stress_field)",
    ),
    (
        9,
        "internal stress across the width per height quintile (probe stress_field)",
    ),
    (
        10,
        "P(F/⟨F⟩) of wall contact forces (probe wall_force_distribution)",
    ),
];

/// What to draw and where.
pub struct PlotOptions {
    /// Output folder.
    pub out: PathBuf,
    /// PNG or SVG.
    pub format: Format,
    /// Image size [px].
    pub size: (u32, u32),
    /// The sweep axis of the height (for figs. 3, 5).
    pub axis: String,
    /// More results folders drawn beside the first one's (figs. 3, 5, 11: their series too;
    /// fig. 12: the wall normal stress of each folder's tallest column).
    pub with: Vec<PathBuf>,
}

/// The completed runs of `dir` and of `o.with` (each folder its own data set when there are
/// several, [`points::load_sets`]).
fn load_rows(dir: &Path, o: &PlotOptions) -> Result<Vec<PointRow>> {
    let mut all = vec![dir.to_path_buf()];
    all.extend(o.with.iter().cloned());
    Ok(points::completed(points::load_sets(&all)?).0)
}

fn ext(f: Format) -> &'static str {
    if f == Format::Png { "png" } else { "svg" }
}

fn missing(what: &str, probe: &str, dir: &Path) -> AnalysisError {
    AnalysisError::Data(format!(
        "{}: no {what} — add `{probe}` to a stage of the .silo file (e.g. the lower stage) and run it again",
        dir.display()
    ))
}

/// Point folders under `dir` with their rows (one folder: itself).
fn point_dirs(dir: &Path) -> Result<Vec<(PathBuf, PointRow)>> {
    let rows = points::load(dir)?;
    let mut out = Vec::new();
    for r in rows {
        if r.source.ends_with("manifest.json") {
            let d = Path::new(&r.source)
                .parent()
                .unwrap_or(Path::new("."))
                .to_path_buf();
            out.push((d, r));
        }
    }
    if out.is_empty() {
        return Err(AnalysisError::Data(format!(
            "{}: no point folders (point_*/manifest.json) — this figure needs a run's tables, not only a summary",
            dir.display()
        )));
    }
    Ok(out)
}

/// Up to `k` groups of points (seeds together), evenly chosen by grain count, labelled by the
/// coordinates that differ between groups.
fn pick_groups(pts: &[(PathBuf, PointRow)], k: usize) -> Vec<(String, Vec<(PathBuf, PointRow)>)> {
    let mut g: BTreeMap<(usize, String), Vec<(PathBuf, PointRow)>> = BTreeMap::new();
    for (d, r) in pts {
        let key = serde_json::to_string(&r.point_key()).unwrap_or_default();
        g.entry((r.grains, key))
            .or_default()
            .push((d.clone(), r.clone()));
    }
    let all: Vec<Vec<(PathBuf, PointRow)>> = g.into_values().collect();
    let chosen: Vec<Vec<(PathBuf, PointRow)>> = if all.len() <= k {
        all
    } else {
        let n = all.len();
        (0..k)
            .map(|i| all[(i * (n - 1)) / (k - 1).max(1)].clone())
            .collect()
    };
    let keys: Vec<Vec<(String, f64)>> = chosen.iter().map(|v| v[0].1.point_key()).collect();
    let varies = |name: &str| {
        let vals: Vec<f64> = keys
            .iter()
            .filter_map(|k| k.iter().find(|c| c.0 == name).map(|c| c.1))
            .collect();
        vals.windows(2).any(|w| w[0] != w[1])
    };
    chosen
        .into_iter()
        .zip(&keys)
        .map(|(v, key)| {
            let parts: Vec<String> = key
                .iter()
                .filter(|c| varies(&c.0))
                .map(|(k, x)| format!("{k} = {}", num(*x)))
                .collect();
            let label = if parts.is_empty() {
                format!("N = {}", v[0].1.grains)
            } else {
                parts.join(", ")
            };
            (label, v)
        })
        .collect()
}

fn save_xy(path: &Path, o: &PlotOptions, xy: &Xy) -> Result<()> {
    chart::render(
        path,
        o.size,
        o.format,
        &|a| chart::draw_xy(a, xy, 16),
        &|a| chart::draw_xy(a, xy, 16),
    )
}

/// Fig. 3 (4, 11): σ_zz at the base vs H, seed means with standard errors, and the fits.
/// `normalise`: fig. 5, σ_zz/L vs H/L.
pub fn stress_vs_height(dir: &Path, o: &PlotOptions, normalise: bool) -> Result<PathBuf> {
    let rows = load_rows(dir, o)?;
    let (fits, errs) = fit_all(
        &rows,
        &FitOptions {
            axis: o.axis.clone(),
            bootstrap: 0,
            ..Default::default()
        },
    );
    if fits.is_empty() {
        return Err(AnalysisError::Data(format!(
            "nothing to plot: {}",
            errs.join("; ")
        )));
    }
    let mut xy = Xy {
        title: if normalise {
            "σ_zz/L at the base vs aspect ratio H/L".into()
        } else {
            "σ_zz at the base vs column height".into()
        },
        x_label: if normalise {
            "H/L".into()
        } else {
            "column height H [cm]".into()
        },
        y_label: if normalise {
            "σ_zz/L [dyn/cm²]".into()
        } else {
            "σ_zz [dyn/cm]".into()
        },
        ..Default::default()
    };
    for (i, f) in fits.iter().enumerate() {
        let l = if normalise { f.width } else { 1.0 };
        let name = f.label.split(": ").nth(1).unwrap_or(&f.label).to_string();
        let name = if o.with.is_empty() {
            name
        } else {
            format!("{}: {name}", f.experiment.split('/').next().unwrap_or(""))
        };
        xy.series.push(Series {
            name: format!("{name}: K = {:.2}, α = {:.2}", f.free.k, f.free.alpha),
            pts: f
                .points
                .iter()
                .map(|p| (p.height / l, p.stress / l, p.stress_sem / l))
                .collect(),
            style: Style::Points,
            color: i,
        });
        let hmax = f.points.iter().map(|p| p.height).fold(0.0, f64::max) * 1.05;
        // The law as a smooth curve (400 samples of H, the series' mean ρ_b): ours solid, the
        // paper's Table I fit for the same L, μ, R_ave, ΔR dashed in the same colour.
        // (a dashed line restarts its pattern on every segment: 50 segments keep the dashes)
        let curve = |k: f64, alpha: f64, n: usize| -> Vec<(f64, f64, f64)> {
            (0..=n)
                .map(|j| {
                    let h = hmax * j as f64 / n as f64;
                    let s = janssen(h, k, alpha, f.rho_b, f.gravity, f.width, f.wall_friction);
                    (h / l, s / l, f64::NAN)
                })
                .collect()
        };
        let k = if f.free.k.is_finite() { f.free.k } else { 0.0 };
        xy.series.push(Series {
            name: String::new(),
            pts: curve(k, f.free.alpha, 400),
            style: Style::Line,
            color: i,
        });
        if let Some(p) =
            crate::paper::table_i(f.width, f.wall_friction, f.radius_mean, f.radius_half_width)
        {
            xy.series.push(Series {
                name: format!("paper: K = {:.2}, α = {:.2}", p.k, p.alpha),
                pts: curve(p.k, p.alpha, 50),
                style: Style::Dashed,
                color: i,
            });
        }
    }
    let path = o.out.join(format!(
        "fig{}.{}",
        if normalise { 5 } else { 3 },
        ext(o.format)
    ));
    save_xy(&path, o, &xy)?;
    Ok(path)
}

/// Fig. 6: σ_zz at the base vs the width L for columns holding the same weight per width, with
/// Janssen's law at α = 1 (K fitted, each L at its own mean height), and an inset of the column
/// height vs L.
pub fn stress_vs_width(dir: &Path, o: &PlotOptions) -> Result<PathBuf> {
    let (rows, _) = points::completed(points::load(dir)?);
    let (pts, p, rho) = crate::fit::fit_over_width(&rows)?;
    let (g, mu) = (rows[0].gravity, rows[0].wall_friction);
    let (l0, l1) = (pts[0].width, pts[pts.len() - 1].width);
    let hbar = pts.iter().map(|q| q.height).sum::<f64>() / pts.len() as f64;
    let curve_of = |k: f64, n: usize| -> Vec<(f64, f64, f64)> {
        (0..=n)
            .map(|j| {
                let l = l0 + (l1 - l0) * j as f64 / n as f64;
                (l, janssen(hbar, k, 1.0, rho, g, l, mu), f64::NAN)
            })
            .collect()
    };
    let curve = curve_of(p.k, 400);
    let main = Xy {
        title: "σ_zz at the base vs width, fixed weight per width".into(),
        x_label: "silo width L [cm]".into(),
        y_label: "σ_zz [dyn/cm]".into(),
        series: vec![
            Series {
                name: "seed means".into(),
                pts: pts
                    .iter()
                    .map(|q| (q.width, q.stress, q.stress_sem))
                    .collect(),
                style: Style::Points,
                color: 0,
            },
            Series {
                name: format!(
                    "Janssen, α = 1: K = {:.3} ± {:.3} (at the mean H)",
                    p.k, p.k_err
                ),
                pts: curve,
                style: Style::Line,
                color: 1,
            },
            Series {
                name: format!(
                    "paper: K = {:.2} ± {:.2} (α = 1, mean H 98.7 cm)",
                    crate::paper::FIG6.k,
                    crate::paper::FIG6.k_err
                ),
                pts: curve_of(crate::paper::FIG6.k, 50),
                style: Style::Dashed,
                color: 1,
            },
        ],
        ..Default::default()
    };
    let inset = Xy {
        title: "column height".into(),
        x_label: "L [cm]".into(),
        y_label: "H [cm]".into(),
        series: vec![Series {
            name: String::new(),
            pts: pts
                .iter()
                .map(|q| (q.width, q.height, q.height_sem))
                .collect(),
            style: Style::Points,
            color: 2,
        }],
        ..Default::default()
    };
    let out = o.out.join(format!("fig6.{}", ext(o.format)));
    let (wpx, hpx) = o.size;
    let m = (hpx as i32 * 3 / 5, 70, wpx as i32 * 3 / 5, 30);
    chart::render(
        &out,
        o.size,
        o.format,
        &|a| chart::draw_with_inset(a, &main, &inset, m),
        &|a| chart::draw_with_inset(a, &main, &inset, m),
    )?;
    Ok(out)
}

/// Fig. 2: base normal force and wall tangential forces vs time in the lowering stage of one
/// point (the tallest, first seed), with an inset around the largest avalanche.
pub fn forces_vs_time(dir: &Path, o: &PlotOptions) -> Result<PathBuf> {
    let pts = point_dirs(dir)?;
    let (d, _) = pts
        .iter()
        .max_by_key(|(_, r)| (r.grains, std::cmp::Reverse(r.seed)))
        .ok_or_else(|| AnalysisError::Data("no points".into()))?;
    let path = d.join("forces.parquet");
    if !path.is_file() {
        return Err(missing(
            "forces.parquet",
            "probe wall_forces every 100 steps",
            d,
        ));
    }
    let t = table::read(&path)?;
    let (time, bz) = (t.f("time", &path)?, t.f("base_z", &path)?);
    let rows: Vec<usize> = (1..t.rows).filter(|&i| bz[i] != bz[i - 1]).collect();
    if rows.len() < 3 {
        return Err(missing(
            "wall-force samples while the base moves",
            "probe wall_forces every 100 steps (in the lower stage)",
            d,
        ));
    }
    let t0 = time[rows[0]];
    let col = |n: &str| -> Result<Vec<(f64, f64, f64)>> {
        let v = t.f(n, &path)?;
        Ok(rows
            .iter()
            .map(|&i| (time[i] - t0, v[i], f64::NAN))
            .collect())
    };
    let (bn, lt, rt) = (
        col("base_normal")?,
        col("left_tangential")?,
        col("right_tangential")?,
    );
    let series = |pts: &[(f64, f64, f64)], name: &str, c: usize| Series {
        name: name.into(),
        pts: pts.to_vec(),
        style: Style::Line,
        color: c,
    };
    let full = Xy {
        title: format!(
            "Forces during lowering ({})",
            d.file_name().and_then(|n| n.to_str()).unwrap_or("")
        ),
        x_label: "time since the base started moving [s]".into(),
        y_label: "force [dyn]".into(),
        series: vec![
            series(&bn, "base normal", 0),
            series(&lt, "left wall tangential", 1),
            series(&rt, "right wall tangential", 2),
        ],
        ..Default::default()
    };
    // The largest avalanche found by the detector (crate::avalanche), else the largest drop of
    // the base force over 5 samples.
    let times: Vec<f64> = bn.iter().map(|p| p.0).collect();
    let base: Vec<f64> = bn.iter().map(|p| p.1).collect();
    let wall: Vec<f64> = lt.iter().zip(&rt).map(|(a, b)| a.1 + b.1).collect();
    let events = crate::avalanche::detect(
        &times,
        &base,
        &wall,
        None,
        &crate::avalanche::Detector::default(),
    );
    let w = 5.min(bn.len() - 1);
    let j = match events.iter().min_by(|a, b| a.d_base.total_cmp(&b.d_base)) {
        Some(e) => e.end,
        None => (w..bn.len())
            .min_by(|&a, &b| (bn[a].1 - bn[a - w].1).total_cmp(&(bn[b].1 - bn[b - w].1)))
            .unwrap_or(w),
    };
    let (lo, hi) = (j.saturating_sub(60), (j + 60).min(bn.len() - 1));
    let zoom = |v: &[(f64, f64, f64)]| v[lo..=hi].to_vec();
    let inset = Xy {
        title: "largest avalanche".into(),
        x_label: "t [s]".into(),
        y_label: "dyn".into(),
        series: vec![
            series(&zoom(&bn), "", 0),
            series(&zoom(&lt), "", 1),
            series(&zoom(&rt), "", 2),
        ],
        ..Default::default()
    };
    let out = o.out.join(format!("fig2.{}", ext(o.format)));
    let m = chart::inset_margins(&full, o.size);
    chart::render(
        &out,
        o.size,
        o.format,
        &|a| chart::draw_with_inset(a, &full, &inset, m),
        &|a| chart::draw_with_inset(a, &full, &inset, m),
    )?;
    Ok(out)
}

/// Seed means: key column values → (means, standard errors, runs) of the value columns.
type SeedMeans = BTreeMap<Vec<String>, (Vec<f64>, Vec<f64>, usize)>;

/// A seed-averaged stress field: (label, column height [cm], width [cm], cells
/// (x, z, [σ_xx, σ_xz, σ_zx, σ_zz])).
type Cells = (String, f64, f64, Vec<(f64, f64, [f64; 4])>);

/// Averages a per-point table over the seeds of a group: key columns → mean and sem of values.
fn seed_mean(
    group: &[(PathBuf, PointRow)],
    file: &str,
    keys: &[&str],
    vals: &[&str],
    filter: &dyn Fn(&table::Frame, usize) -> bool,
) -> Result<SeedMeans> {
    let mut acc: BTreeMap<Vec<String>, Vec<Vec<f64>>> = BTreeMap::new();
    let mut nk = BTreeMap::new();
    for (d, _) in group {
        let path = d.join(file);
        if !path.is_file() {
            continue;
        }
        let t = table::read(&path)?;
        for i in 0..t.rows {
            if !filter(&t, i) {
                continue;
            }
            let key: Vec<String> = keys
                .iter()
                .map(|k| {
                    t.text
                        .get(*k)
                        .map(|c| c[i].clone())
                        .or_else(|| t.num.get(*k).map(|c| format!("{:012.4}", c[i])))
                        .unwrap_or_default()
                })
                .collect();
            let v: Vec<f64> = vals
                .iter()
                .map(|c| t.num.get(*c).map(|x| x[i]).unwrap_or(f64::NAN))
                .collect();
            acc.entry(key.clone()).or_default().push(v);
            *nk.entry(key).or_insert(0usize) += 1;
        }
    }
    Ok(acc
        .into_iter()
        .map(|(k, rows)| {
            let n = rows.len() as f64;
            let m: Vec<f64> = (0..vals.len())
                .map(|c| rows.iter().map(|r| r[c]).sum::<f64>() / n)
                .collect();
            let s: Vec<f64> = (0..vals.len())
                .map(|c| {
                    if rows.len() < 2 {
                        f64::NAN
                    } else {
                        (rows.iter().map(|r| (r[c] - m[c]).powi(2)).sum::<f64>() / (n - 1.0) / n)
                            .sqrt()
                    }
                })
                .collect();
            (k, (m, s, rows.len()))
        })
        .collect())
}

/// A profile drawn as figs. 7 and 12 draw it: its points with their errors (named `name` in the
/// legend) and, in the same colour, their [`smooth`]ing with bandwidth `bw`.
fn points_and_smooth(xy: &mut Xy, name: &str, pts: Vec<(f64, f64, f64)>, bw: f64, color: usize) {
    let line = smooth(&pts, bw);
    xy.series.push(Series {
        name: name.to_string(),
        pts,
        style: Style::Points,
        color,
    });
    xy.series.push(Series {
        name: String::new(),
        pts: line,
        style: Style::Line,
        color,
    });
}

/// Weighted Gaussian smoother (bandwidth `bw` in x units), weights 1/(sem² + s̃²) with s̃ the
/// median sem (so that a bin whose error happens to be tiny does not dominate; 1 where unknown).
pub fn smooth(pts: &[(f64, f64, f64)], bw: f64) -> Vec<(f64, f64, f64)> {
    let mut e: Vec<f64> = pts.iter().map(|p| p.2).filter(|e| e.is_finite()).collect();
    e.sort_by(f64::total_cmp);
    let med = e.get(e.len() / 2).copied().unwrap_or(0.0);
    pts.iter()
        .map(|&(x, _, _)| {
            let (mut sw, mut sy) = (0.0, 0.0);
            for &(xj, yj, ej) in pts {
                let var = if ej.is_finite() {
                    ej * ej + med * med
                } else {
                    0.0
                };
                let w = (-0.5 * ((x - xj) / bw).powi(2)).exp() / if var > 0.0 { var } else { 1.0 };
                sw += w;
                sy += w * yj;
            }
            (x, sy / sw.max(1e-300), f64::NAN)
        })
        .collect()
}

/// Figs. 7 and 12: wall normal and tangential stress vs height above the base (both walls and
/// the seeds averaged), smoothed (Gaussian, bandwidth 2 bins, weights 1/sem²), with the
/// hydrostatic line ρ_b g (H − z) dashed.
pub fn wall_stress(dir: &Path, o: &PlotOptions) -> Result<Vec<PathBuf>> {
    let pts = point_dirs(dir)?;
    let groups = pick_groups(&pts, 4);
    let mut normal = Xy {
        title: "Wall normal stress".into(),
        x_label: "height above the base z [cm]".into(),
        y_label: "σ_n [dyn/cm]".into(),
        ..Default::default()
    };
    let mut tang = Xy {
        title: "Wall tangential stress".into(),
        x_label: "height above the base z [cm]".into(),
        y_label: "σ_t [dyn/cm]".into(),
        ..Default::default()
    };
    let mut any = false;
    for (c, (label, g)) in groups.iter().enumerate() {
        let m = seed_mean(
            g,
            "wall_profile.parquet",
            &["bin"],
            &["z_low", "z_high", "normal_stress", "tangential_stress"],
            &|t, i| t.text.get("stage").map(|s| s[i] == "lower").unwrap_or(true),
        )?;
        if m.is_empty() {
            continue;
        }
        any = true;
        let mut n_pts: Vec<(f64, f64, f64)> = m
            .values()
            .map(|(v, s, _)| (0.5 * (v[0] + v[1]), v[2], s[2]))
            .collect();
        let mut t_pts: Vec<(f64, f64, f64)> = m
            .values()
            .map(|(v, s, _)| (0.5 * (v[0] + v[1]), v[3], s[3]))
            .collect();
        n_pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        t_pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let bw = 2.0
            * m.values()
                .next()
                .map(|(v, _, _)| v[1] - v[0])
                .unwrap_or(1.0);
        points_and_smooth(&mut normal, label, n_pts, bw, c);
        points_and_smooth(&mut tang, label, t_pts, bw, c);
        let h = g.iter().map(|p| p.1.column_height).sum::<f64>() / g.len() as f64;
        let rho = g.iter().map(|p| p.1.bulk_density).sum::<f64>() / g.len() as f64;
        let gr = g[0].1.gravity;
        normal.series.push(Series {
            name: if c == 0 {
                "hydrostatic ρ_b g (H − z)".into()
            } else {
                String::new()
            },
            pts: vec![(0.0, rho * gr * h, f64::NAN), (h, 0.0, f64::NAN)],
            style: Style::Dashed,
            color: 99,
        });
    }
    if !any {
        return Err(missing(
            "rows in wall_profile.parquet (no wall_profile probe ran)",
            "probe wall_profile bin = 1 cm every 10000 steps",
            dir,
        ));
    }
    let a = o.out.join(format!("fig7a.{}", ext(o.format)));
    let b = o.out.join(format!("fig7b.{}", ext(o.format)));
    save_xy(&a, o, &normal)?;
    save_xy(&b, o, &tang)?;
    Ok(vec![a, b])
}

/// Fig. 12 across folders (`silo plot DIR --with DIR2 … --figure 12`): the wall normal (fig12a)
/// and tangential (fig12b) stress (both walls and the seeds averaged, `lower` stage) of each
/// folder's tallest column against the height above the base, with standard errors, smoothed as
/// fig. 7, and each column's hydrostatic ρ_b g (H − z) dashed beside the normal stress. When the
/// folders' widths differ both axes are divided by L (z/L; σ / (ρ_b g L)), so that silos of the
/// same R_ave/L and H/L can be laid over each other (the paper's §IV.D claim), and the profiles
/// are re-binned to a common Δ(z/L) = 0.1 (the mean of the bins inside, errors combined), so
/// that the wide silo's grain-scale bins are smoothed over the same fraction of its width as
/// the narrow one's.
pub fn wall_compare(dir: &Path, o: &PlotOptions) -> Result<Vec<PathBuf>> {
    const SCALED_BIN: f64 = 0.1;
    let mut groups = Vec::new();
    for d in std::iter::once(dir).chain(o.with.iter().map(|p| p.as_path())) {
        let pts = point_dirs(d)?;
        let top = pts.iter().map(|p| p.1.grains).max().unwrap_or(0);
        let g: Vec<(PathBuf, PointRow)> = pts.into_iter().filter(|p| p.1.grains == top).collect();
        groups.push((d.to_path_buf(), g));
    }
    let widths: Vec<f64> = groups.iter().map(|g| g.1[0].1.width).collect();
    let scaled = widths.windows(2).any(|w| (w[0] - w[1]).abs() > 1e-9);
    let panel = |what: &str, sym: &str| Xy {
        title: if scaled {
            format!("Wall {what} stress, scaled by the width")
        } else {
            format!("Wall {what} stress")
        },
        x_label: if scaled {
            "z / L".into()
        } else {
            "height above the base z [cm]".into()
        },
        y_label: if scaled {
            format!("{sym} / (ρ_b g L)")
        } else {
            format!("{sym} [dyn/cm]")
        },
        ..Default::default()
    };
    let mut normal = panel("normal", "σ_n");
    let mut tang = panel("tangential", "σ_t");
    for (c, (d, g)) in groups.iter().enumerate() {
        let r = &g[0].1;
        let rho = g.iter().map(|p| p.1.bulk_density).sum::<f64>() / g.len() as f64;
        let h = g.iter().map(|p| p.1.column_height).sum::<f64>() / g.len() as f64;
        let (sx, sy) = if scaled {
            (r.width, rho * r.gravity * r.width)
        } else {
            (1.0, 1.0)
        };
        let m = seed_mean(
            g,
            "wall_profile.parquet",
            &["bin"],
            &["z_low", "z_high", "normal_stress", "tangential_stress"],
            &|t, i| t.text.get("stage").map(|s| s[i] == "lower").unwrap_or(true),
        )?;
        if m.is_empty() {
            return Err(missing(
                "rows in wall_profile.parquet (no wall_profile probe ran)",
                "probe wall_profile bin = 1 cm every 10000 steps",
                d,
            ));
        }
        let bin = m
            .values()
            .next()
            .map(|(v, _, _)| (v[1] - v[0]) / sx)
            .unwrap_or(1.0);
        let profile = |col: usize| {
            let mut pts: Vec<(f64, f64, f64)> = m
                .values()
                .map(|(v, s, _)| (0.5 * (v[0] + v[1]) / sx, v[col] / sy, s[col] / sy))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            if scaled && bin < SCALED_BIN {
                rebin(&pts, SCALED_BIN)
            } else {
                pts
            }
        };
        let bw = 2.0 * if scaled { bin.max(SCALED_BIN) } else { bin };
        let name = format!(
            "L = {} cm, R = {} ± {} cm, N = {} ({} seeds)",
            num(r.width),
            num(r.radius_mean),
            num(r.radius_half_width),
            r.grains,
            g.len()
        );
        points_and_smooth(&mut normal, &name, profile(2), bw, c);
        points_and_smooth(&mut tang, &name, profile(3), bw, c);
        normal.series.push(Series {
            name: if c == 0 {
                "hydrostatic ρ_b g (H − z)".into()
            } else {
                String::new()
            },
            pts: vec![
                (0.0, rho * r.gravity * h / sy, f64::NAN),
                (h / sx, 0.0, f64::NAN),
            ],
            style: Style::Dashed,
            color: c,
        });
    }
    let a = o.out.join(format!("fig12a.{}", ext(o.format)));
    let b = o.out.join(format!("fig12b.{}", ext(o.format)));
    save_xy(&a, o, &normal)?;
    save_xy(&b, o, &tang)?;
    Ok(vec![a, b])
}

/// Profile points (x, y, sem) re-binned to bins of width `w` in x (starting at 0): the mean x
/// and y of the points inside, the sem combined as √(Σ sem²) / n (NaN if any is).
fn rebin(pts: &[(f64, f64, f64)], w: f64) -> Vec<(f64, f64, f64)> {
    let mut acc: BTreeMap<i64, (f64, f64, f64, usize)> = BTreeMap::new();
    for &(x, y, s) in pts {
        let e = acc
            .entry((x / w).floor() as i64)
            .or_insert((0.0, 0.0, 0.0, 0));
        e.0 += x;
        e.1 += y;
        e.2 += s * s;
        e.3 += 1;
    }
    acc.into_values()
        .map(|(x, y, s2, n)| {
            let n = n as f64;
            (x / n, y / n, s2.sqrt() / n)
        })
        .collect()
}

/// Stress cells of the tallest point, seed-averaged: (i, j) → (x, z, sxx, sxz, szx, szz).
fn stress_cells(dir: &Path) -> Result<Cells> {
    let pts = point_dirs(dir)?;
    let groups = pick_groups(&pts, 1000);
    let (label, g) = groups
        .last()
        .cloned()
        .ok_or_else(|| AnalysisError::Data("no points".into()))?;
    let m = seed_mean(
        &g,
        "stress_field.parquet",
        &["i", "j"],
        &["x", "z", "sxx", "sxz", "szx", "szz"],
        &|t, i| t.text.get("stage").map(|s| s[i] == "lower").unwrap_or(true),
    )?;
    if m.is_empty() {
        return Err(missing(
            "rows of the lower stage in stress_field.parquet (no stress_field probe ran there)",
            "probe stress_field cells_across = 20 every 10000 steps",
            dir,
        ));
    }
    let h = g.iter().map(|p| p.1.column_height).sum::<f64>() / g.len() as f64;
    let width = g[0].1.width;
    Ok((
        label,
        h,
        width,
        m.values()
            .map(|(v, _, _)| (v[0], v[1], [v[2], v[3], v[4], v[5]]))
            .collect(),
    ))
}

/// Fig. 8: maps of (σ_xx + σ_zz)/2 and (σ_xz + σ_zx)/2, normalised by their maximum |value|.
pub fn stress_maps(dir: &Path, o: &PlotOptions) -> Result<Vec<PathBuf>> {
    let (label, h, width, cells) = stress_cells(dir)?;
    let xs: Vec<f64> = {
        let mut v: Vec<f64> = cells.iter().map(|c| c.0).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let dx = if xs.len() > 1 { xs[1] - xs[0] } else { width };
    let zs: Vec<f64> = {
        let mut v: Vec<f64> = cells.iter().map(|c| c.1).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let dz = if zs.len() > 1 { zs[1] - zs[0] } else { dx };
    let mut out = Vec::new();
    for (name, f, div) in [
        (
            "a",
            (|s: [f64; 4]| 0.5 * (s[0] + s[3])) as fn([f64; 4]) -> f64,
            false,
        ),
        (
            "b",
            (|s: [f64; 4]| 0.5 * (s[1] + s[2])) as fn([f64; 4]) -> f64,
            true,
        ),
    ] {
        let vals: Vec<f64> = cells.iter().map(|c| f(c.2)).collect();
        let max = vals.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-300);
        let map = CellMap {
            title: format!(
                "{} / max\n{label}; max {:.3e} dyn/cm",
                if div {
                    "(σ_xz + σ_zx)/2"
                } else {
                    "(σ_xx + σ_zz)/2"
                },
                max
            ),
            cells: cells
                .iter()
                .zip(&vals)
                .filter(|(c, _)| c.1 <= h + dz)
                .map(|(c, v)| {
                    (
                        c.0 - dx / 2.0,
                        c.0 + dx / 2.0,
                        c.1 - dz / 2.0,
                        c.1 + dz / 2.0,
                        v / max,
                    )
                })
                .collect(),
            range: if div { (-1.0, 1.0) } else { (0.0, 1.0) },
            diverging: div,
        };
        // A tall narrow image: the column's aspect, within limits.
        // At least 300 px of map, so that the title's two lines and the ticks fit; the colour
        // bar takes 6 font sizes beside it.
        let aspect = ((h / width).clamp(0.5, 4.0) * 0.8) as f32;
        let size = (((o.size.1 as f32 / aspect) as u32).max(300) + 140, o.size.1);
        let path = o.out.join(format!("fig8{name}.{}", ext(o.format)));
        chart::render(
            &path,
            size,
            o.format,
            &|a| chart::draw_cells(a, &map, 14),
            &|a| chart::draw_cells(a, &map, 14),
        )?;
        out.push(path);
    }
    Ok(out)
}

/// Fig. 9: the internal normal and tangential stress across the width, per quintile of the
/// column height (1: bottom … 5: top), averaged over the rows of each quintile.
pub fn stress_quintiles(dir: &Path, o: &PlotOptions) -> Result<Vec<PathBuf>> {
    let (label, h, _, cells) = stress_cells(dir)?;
    let mut out = Vec::new();
    for (name, f, what) in [
        (
            "a",
            (|s: [f64; 4]| 0.5 * (s[0] + s[3])) as fn([f64; 4]) -> f64,
            "(σ_xx + σ_zz)/2 [dyn/cm]",
        ),
        (
            "b",
            (|s: [f64; 4]| 0.5 * (s[1] + s[2])) as fn([f64; 4]) -> f64,
            "(σ_xz + σ_zx)/2 [dyn/cm]",
        ),
    ] {
        let mut xy = Xy {
            title: format!("Stress across the width per height quintile ({label})"),
            x_label: "x [cm]".into(),
            y_label: what.into(),
            ..Default::default()
        };
        for q in 0..5 {
            let mut by_x: BTreeMap<i64, (f64, f64, usize)> = BTreeMap::new();
            for c in cells
                .iter()
                .filter(|c| c.1 >= h * q as f64 / 5.0 && c.1 < h * (q + 1) as f64 / 5.0)
            {
                let e = by_x.entry((c.0 * 1e6) as i64).or_insert((c.0, 0.0, 0));
                e.1 += f(c.2);
                e.2 += 1;
            }
            xy.series.push(Series {
                name: match q {
                    0 => "quintile 1 (bottom)".to_string(),
                    4 => "quintile 5 (top)".to_string(),
                    _ => format!("quintile {}", q + 1),
                },
                pts: by_x
                    .values()
                    .map(|(x, s, n)| (*x, s / *n as f64, f64::NAN))
                    .collect(),
                style: Style::Line,
                color: q,
            });
        }
        let path = o.out.join(format!("fig9{name}.{}", ext(o.format)));
        save_xy(&path, o, &xy)?;
        out.push(path);
    }
    Ok(out)
}

/// Fig. 10: P(F/⟨F⟩) of the side walls' contact forces, normal and tangential (log scale).
pub fn force_distribution(dir: &Path, o: &PlotOptions) -> Result<Vec<PathBuf>> {
    let pts = point_dirs(dir)?;
    let groups = pick_groups(&pts, 4);
    let mut out = Vec::new();
    for (name, col, what) in [
        ("a", "normal", "F_n/⟨F_n⟩"),
        ("b", "tangential", "F_t/⟨|F_t|⟩"),
    ] {
        let mut xy = Xy {
            title: format!("Distribution of wall contact forces ({col})"),
            x_label: what.into(),
            y_label: "P".into(),
            log_y: true,
            ..Default::default()
        };
        let mut any = false;
        for (c, (label, g)) in groups.iter().enumerate() {
            let mut v = Vec::new();
            for (d, _) in g {
                let path = d.join("wall_forces.parquet");
                if !path.is_file() {
                    continue;
                }
                let t = table::read(&path)?;
                if t.rows == 0 {
                    continue; // the probe ran, but took no sample in the stage
                }
                let (wall, f) = (t.s("wall", &path)?, t.f(col, &path)?);
                v.extend((0..t.rows).filter(|&i| wall[i] != "base").map(|i| f[i]));
            }
            if v.len() < 10 {
                continue;
            }
            any = true;
            let mean = v.iter().map(|x| x.abs()).sum::<f64>() / v.len() as f64;
            let x: Vec<f64> = v.iter().map(|f| f / mean.max(1e-300)).collect();
            let (lo, hi) = (
                x.iter().copied().fold(f64::INFINITY, f64::min),
                x.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            );
            let bins = 40;
            let wdt = ((hi - lo) / bins as f64).max(1e-12);
            let mut cnt = vec![0usize; bins];
            for xi in &x {
                cnt[(((xi - lo) / wdt) as usize).min(bins - 1)] += 1;
            }
            xy.series.push(Series {
                name: label.clone(),
                pts: cnt
                    .iter()
                    .enumerate()
                    .filter(|(_, n)| **n > 0)
                    .map(|(k, n)| {
                        (
                            lo + (k as f64 + 0.5) * wdt,
                            *n as f64 / (x.len() as f64 * wdt),
                            f64::NAN,
                        )
                    })
                    .collect(),
                style: Style::Points,
                color: c,
            });
        }
        if !any {
            return Err(missing(
                "rows in wall_forces.parquet (no wall_force_distribution probe ran)",
                "probe wall_force_distribution every 100000 steps",
                dir,
            ));
        }
        let path = o.out.join(format!("fig10{name}.{}", ext(o.format)));
        save_xy(&path, o, &xy)?;
        out.push(path);
    }
    Ok(out)
}

/// Fig. 1: the last snapshot of the tallest point: disks, and the normal contact forces
/// reconstructed from the overlaps (k_n ξ: the elastic part, the whole force at rest) as lines
/// between centres whose width scales with the force.
pub fn force_chains(dir: &Path, o: &PlotOptions) -> Result<PathBuf> {
    let pts = point_dirs(dir)?;
    let (d, r) = pts
        .iter()
        .max_by_key(|(_, r)| (r.grains, std::cmp::Reverse(r.seed)))
        .ok_or_else(|| AnalysisError::Data("no points".into()))?;
    let snaps = d.join("snapshots");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&snaps)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "dump"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    let Some(file) = files.last() else {
        return Err(missing(
            "snapshots/*.dump",
            "probe snapshot every 1000000 steps",
            d,
        ));
    };
    let text = std::fs::read_to_string(file).map_err(|e| AnalysisError::File {
        path: file.display().to_string(),
        message: e.to_string(),
    })?;
    let mut disks: Vec<(f64, f64, f64)> = Vec::new();
    let mut in_atoms = false;
    for line in text.lines() {
        if line.starts_with("ITEM: ATOMS") {
            in_atoms = true;
            continue;
        }
        if line.starts_with("ITEM:") {
            in_atoms = false;
        }
        if in_atoms {
            let v: Vec<f64> = line
                .split_whitespace()
                .filter_map(|x| x.parse().ok())
                .collect();
            if v.len() >= 4 {
                disks.push((v[2], v[3], v[1]));
            }
        }
    }
    if disks.is_empty()
        || disks
            .iter()
            .any(|d| !(d.0.is_finite() && d.1.is_finite() && d.2 > 0.0))
    {
        return Err(AnalysisError::File {
            path: file.display().to_string(),
            message: "holds no readable grains (expected LAMMPS dump lines `id radius x y z …` after `ITEM: ATOMS`, with finite positions and radii > 0): is it a silo snapshot?".into(),
        });
    }
    // Contacts: pairs closer than the sum of radii (a cell grid of 2 R_max).
    let rmax = disks.iter().map(|d| d.2).fold(0.0, f64::max).max(1e-9);
    let cell = 2.0 * rmax;
    let mut grid: BTreeMap<(i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, dk) in disks.iter().enumerate() {
        grid.entry(((dk.0 / cell).floor() as i64, (dk.1 / cell).floor() as i64))
            .or_default()
            .push(i);
    }
    let mut bonds = Vec::new();
    for (i, a) in disks.iter().enumerate() {
        let (cx, cz) = ((a.0 / cell).floor() as i64, (a.1 / cell).floor() as i64);
        for dx in -1..=1 {
            for dz in -1..=1 {
                for &j in grid
                    .get(&(cx + dx, cz + dz))
                    .map(|v| v.as_slice())
                    .unwrap_or(&[])
                {
                    if j <= i {
                        continue;
                    }
                    let b = disks[j];
                    let dist = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
                    let xi = a.2 + b.2 - dist;
                    if xi > 0.0 {
                        bonds.push((i, j, xi));
                    }
                }
            }
        }
    }
    let fmax = bonds.iter().map(|b| b.2).fold(0.0, f64::max).max(1e-300);
    let width = r.width;
    let top = disks.iter().map(|d| d.1 + d.2).fold(0.0, f64::max);
    let bottom = disks
        .iter()
        .map(|d| d.1 - d.2)
        .fold(f64::INFINITY, f64::min)
        .min(top);
    let hpx = o.size.1.max(400);
    let scale = (hpx as f64 - 80.0) / (top - bottom).max(1e-9);
    let wpx = ((width * scale) as u32 + 100).max(420);
    let title = format!(
        "Force chains, {} grains ({})",
        disks.len(),
        file.file_name().and_then(|n| n.to_str()).unwrap_or("")
    );
    let path = o.out.join(format!("fig1.{}", ext(o.format)));
    macro_rules! draw {
        () => {
            &|a| {
                use plotters::prelude::*;
                let e = |e: plotters::drawing::DrawingAreaErrorKind<_>| format!("{e:?}");
                let mut ch = ChartBuilder::on(a)
                    .caption(&title, ("sans-serif", 14))
                    .margin(10)
                    .x_label_area_size(30)
                    .y_label_area_size(40)
                    .build_cartesian_2d(0.0..width, bottom..top)
                    .map_err(e)?;
                ch.configure_mesh()
                    .disable_mesh()
                    .x_desc("x [cm]")
                    .y_desc("z [cm]")
                    .label_style(("sans-serif", 11))
                    .draw()
                    .map_err(e)?;
                let px = |rr: f64| ((rr * scale) as i32).max(1);
                ch.draw_series(disks.iter().map(|d| {
                    Circle::new((d.0, d.1), px(d.2), RGBColor(200, 200, 200).stroke_width(1))
                }))
                .map_err(e)?;
                ch.draw_series(bonds.iter().map(|&(i, j, f)| {
                    let w = (1.0 + 5.0 * f / fmax) as u32;
                    PathElement::new(
                        vec![(disks[i].0, disks[i].1), (disks[j].0, disks[j].1)],
                        RGBColor(20, 20, 20).stroke_width(w),
                    )
                }))
                .map_err(e)?;
                Ok(())
            }
        };
    }
    chart::render(&path, (wpx, hpx), o.format, draw!(), draw!())?;
    Ok(path)
}

/// Draws `figure` (or every figure whose tables exist, when None) into `o.out`. Returns the
/// files written and, per figure that could not be drawn, why.
pub fn plot(dir: &Path, figure: Option<u32>, o: &PlotOptions) -> (Vec<PathBuf>, Vec<String>) {
    let mut files = Vec::new();
    let mut errs = Vec::new();
    let want: Vec<u32> = match figure {
        Some(4) | Some(11) => vec![3],
        Some(12) if !o.with.is_empty() => vec![12],
        Some(12) => vec![7],
        Some(f) => vec![f],
        None => FIGURES.iter().map(|f| f.0).collect(),
    };
    for f in want {
        let r: Result<Vec<PathBuf>> = match f {
            1 => force_chains(dir, o).map(|p| vec![p]),
            2 => forces_vs_time(dir, o).map(|p| vec![p]),
            3 => stress_vs_height(dir, o, false).map(|p| vec![p]),
            5 => stress_vs_height(dir, o, true).map(|p| vec![p]),
            6 => stress_vs_width(dir, o).map(|p| vec![p]),
            7 => wall_stress(dir, o),
            12 => wall_compare(dir, o),
            8 => stress_maps(dir, o),
            9 => stress_quintiles(dir, o),
            10 => force_distribution(dir, o),
            _ => Err(AnalysisError::Data(format!(
                "no figure {f}: silo plot draws {}",
                FIGURES
                    .iter()
                    .map(|f| f.0.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
        };
        match r {
            Ok(p) => files.extend(p),
            Err(e) => errs.push(format!("figure {f}: {e}")),
        }
    }
    (files, errs)
}

#[cfg(test)]
mod tests {
    use super::rebin;

    /// Six 1/60-wide bins into bins of 0.1: the means of x and y, the errors combined as the
    /// error of a mean (√Σσ² / n); a lone point keeps its own.
    #[test]
    fn rebin_averages_the_bins_inside() {
        let pts: Vec<(f64, f64, f64)> = (0..7)
            .map(|i| ((i as f64 + 0.5) / 60.0, i as f64, 2.0))
            .collect();
        let r = rebin(&pts, 0.1);
        assert_eq!(r.len(), 2);
        assert!((r[0].0 - 3.0 / 60.0).abs() < 1e-12, "{r:?}");
        assert!((r[0].1 - 2.5).abs() < 1e-12);
        assert!((r[0].2 - 2.0 * 6f64.sqrt() / 6.0).abs() < 1e-12);
        assert_eq!(r[1], pts[6]);
    }
}
