//! The tallest column of each series: how close its base is to hydrostatic (σ_zz / ρ_b g H,
//! the paper's §IV.D remark that below R_ave/L ≈ 0.008 Janssen's model loses relevance), and
//! where its internal stress peaks (fig. 8: the paper's maxima, and "the maximum normal stress
//! appears at the center … around a depth of ~2/3 z"), and where the stress on its walls peaks
//! (fig. 7: the normal-stress maximum near 2/3 of the height from the top, the tangential stress
//! largest near the base and negative near the surface).
//!
//! Units: CGS (cm, g, s; 2-D stress in dyn/cm; 1 N/cm = 1e5 dyn/cm).

use crate::points::PointRow;
use crate::table;
use std::collections::BTreeMap;
use std::path::Path;

/// Where a stress map peaks.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Peak {
    /// The largest |value| of one cell of the seed-averaged map [dyn/cm] (what fig. 8
    /// normalises by).
    pub max: f64,
    /// Where the map smoothed over 3 × 3 cells peaks: across the width, x / L (0.5: the centre).
    pub x_over_l: f64,
    /// … and its depth below the column's top, (H − z) / H (0: the free surface, 1: the base).
    pub depth_over_h: f64,
}

/// One fifth of the column's height (fig. 9): how the internal stress lies across the width.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Quintile {
    /// The normal stress (σ_xx + σ_zz) / 2 of the cells in the middle fifth of the width over
    /// that of all the quintile's cells (1: flat across the width; > 1: concentrated at the
    /// centre).
    pub centre_over_mean: f64,
    /// The mean tangential stress (σ_xz + σ_zx) / 2 of the left half of the width [dyn/cm] …
    pub tangential_left: f64,
    /// … and of the right half: opposite signs are the antisymmetric shear of a column held by
    /// its walls; fig. 9b's inversion is these signs flipping between quintiles.
    pub tangential_right: f64,
}

/// The internal stress of the tallest column (`stress_field.parquet`, lower stage).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct InternalStress {
    /// (σ_xx + σ_zz) / 2.
    pub normal: Peak,
    /// (σ_xz + σ_zx) / 2, by |value|.
    pub tangential: Peak,
    /// Each run's own map maximum of |normal| [dyn/cm] (a run's map is noisier than the mean,
    /// so these lie above `normal.max`; their spread is the seeds').
    pub normal_max_runs: Vec<f64>,
    /// … and of |tangential|.
    pub tangential_max_runs: Vec<f64>,
    /// Per fifth of the height H, bottom (cells with z in [0, H/5)) to top.
    pub quintiles: [Quintile; 5],
    /// Runs averaged.
    pub runs: usize,
}

/// The stress on the walls of the tallest column (`wall_profile.parquet`, lower stage, both walls
/// and the runs averaged bin by bin, then a running mean over 5 % of H; the 5 % next to the base
/// and to the top are left out: the base corners and the loose surface).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WallStress {
    /// The smoothed normal stress's maximum [dyn/cm] …
    pub normal_max: f64,
    /// … and its depth below the top, (H − z) / H (the paper: ≈ 2/3).
    pub normal_depth_over_h: f64,
    /// The smoothed tangential stress's maximum [dyn/cm] (upward on the grains: positive) …
    pub tangential_max: f64,
    /// … and its depth below the top / H.
    pub tangential_max_depth_over_h: f64,
    /// The smoothed tangential stress's minimum [dyn/cm] (negative: the walls pull the grains
    /// up, the base sliding down) …
    pub tangential_min: f64,
    /// … and its depth below the top / H.
    pub tangential_min_depth_over_h: f64,
    /// The normal stress over the hydrostatic pressure, Σ σ_n / Σ ρ_b g (H − z) over the bins
    /// of the upper half (z/H in [0.5, 0.9], unsmoothed): 1 where the upper half is hydrostatic
    /// (the paper's fig. 7a, "similar to hydrostatic pressures", for L = 60 and 80 cm).
    pub upper_half_over_hydrostatic: f64,
    /// The mean wall normal stress of the lower half (z < H/2, both walls, unsmoothed) in units
    /// of ρ_b g L, per run, averaged over the runs (the paper's fig. 12: smaller grains press
    /// less) …
    pub lower_normal: f64,
    /// … and its standard error over the runs (NaN with one run).
    pub lower_normal_sem: f64,
    /// The same for the tangential stress [ρ_b g L] (fig. 12's "the tangential stress
    /// saturates") …
    pub lower_tangential: f64,
    /// … and its standard error over the runs.
    pub lower_tangential_sem: f64,
    /// The share of the column's weight the two walls carry, Σ σ_t Δz / (ρ_b g H L) over every
    /// bin of both walls, per run, averaged (the rest rests on the base; the profile averages
    /// the whole lowering, the summary's base stress its late part, so the two need not sum to
    /// 1 while the walls are still mobilising) …
    pub walls_carry: f64,
    /// … and its standard error over the runs.
    pub walls_carry_sem: f64,
    /// The running mean's length [cm].
    pub smoothing: f64,
    /// Runs averaged.
    pub runs: usize,
}

/// The tallest column (the most grains) of one series.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TallestColumn {
    /// The series, as the fit table names it.
    pub label: String,
    /// Grains.
    pub grains: usize,
    /// Completed runs (seeds) of that height.
    pub runs: usize,
    /// Silo width L [cm].
    pub width: f64,
    /// Mean grain radius [cm].
    pub radius_mean: f64,
    /// Column height H, mean over the runs [cm].
    pub height: f64,
    /// Base stress σ_zz, mean over the runs [dyn/cm].
    pub base_stress: f64,
    /// Its standard error over the runs (NaN with one run).
    pub base_stress_sem: f64,
    /// σ_zz / (ρ_b g H) per run, averaged: 1 is hydrostatic, Janssen's saturation is far below.
    pub hydrostatic: f64,
    /// Its standard error over the runs.
    pub hydrostatic_sem: f64,
    /// The internal stress peaks, where the runs wrote a stress field.
    pub internal: Option<InternalStress>,
    /// The wall stress extremes, where the runs wrote a wall profile.
    pub walls: Option<WallStress>,
}

fn mean_sem(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, f64::NAN);
    }
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, (var / n).sqrt())
}

/// The tallest column of the runs of one series (`runs`: its completed points), or None when
/// there are none.
pub fn tallest(label: &str, runs: &[&PointRow], say: &dyn Fn(&str)) -> Option<TallestColumn> {
    let top = runs.iter().map(|r| r.grains).max()?;
    let tall: Vec<&PointRow> = runs.iter().copied().filter(|r| r.grains == top).collect();
    let (height, _) = mean_sem(&tall.iter().map(|r| r.column_height).collect::<Vec<_>>());
    let (base_stress, base_stress_sem) =
        mean_sem(&tall.iter().map(|r| r.base_stress).collect::<Vec<_>>());
    let (hydrostatic, hydrostatic_sem) = mean_sem(
        &tall
            .iter()
            .map(|r| r.base_stress / (r.bulk_density * r.gravity * r.column_height))
            .collect::<Vec<_>>(),
    );
    let dirs: Vec<&Path> = tall
        .iter()
        .filter(|r| r.source.ends_with("manifest.json"))
        .filter_map(|r| Path::new(&r.source).parent())
        .collect();
    let internal = match internal_stress(&dirs, tall[0].width, height) {
        Ok(i) => i,
        Err(e) => {
            say(&format!(
                "note: internal stress of {label}'s tallest column: {e}"
            ));
            None
        }
    };
    let rho_g = tall.iter().map(|r| r.bulk_density * r.gravity).sum::<f64>() / tall.len() as f64;
    let walls = match wall_stress(&dirs, height, tall[0].width, rho_g) {
        Ok(w) => w,
        Err(e) => {
            say(&format!(
                "note: wall stress of {label}'s tallest column: {e}"
            ));
            None
        }
    };
    Some(TallestColumn {
        label: label.to_string(),
        grains: top,
        runs: tall.len(),
        width: tall[0].width,
        radius_mean: tall[0].radius_mean,
        height,
        base_stress,
        base_stress_sem,
        hydrostatic,
        hydrostatic_sem,
        internal,
        walls,
    })
}

/// The wall stress extremes of the points in `dirs` (their `wall_profile.parquet`, rows of the
/// `lower` stage) in a column of height `height` [cm], width `width` [cm] and weight density
/// `rho_g` = ρ_b g [dyn/cm³ in 2-D: g/cm² × cm/s² / cm]; None when no point wrote a profile or
/// the column spans too few bins to smooth.
pub fn wall_stress(
    dirs: &[&Path],
    height: f64,
    width: f64,
    rho_g: f64,
) -> crate::Result<Option<WallStress>> {
    // bin index → (z centre, Σ normal, Σ tangential, count) over walls and runs.
    let mut bins: BTreeMap<i64, (f64, f64, f64, usize)> = BTreeMap::new();
    let mut runs = 0;
    let mut dz = f64::NAN;
    // Per run: (lower-half normal, lower-half tangential) [ρ_b g L], the walls' share of the weight.
    let (mut lower_n, mut lower_t, mut carry) = (vec![], vec![], vec![]);
    let unit = rho_g * width;
    for d in dirs {
        let path = d.join("wall_profile.parquet");
        if !path.is_file() {
            continue;
        }
        let t = table::read(&path)?;
        let bin = t.f("bin", &path)?;
        let (lo, hi) = (t.f("z_low", &path)?, t.f("z_high", &path)?);
        let (sn, st) = (
            t.f("normal_stress", &path)?,
            t.f("tangential_stress", &path)?,
        );
        let stage = t.text.get("stage");
        let mut any = false;
        let (mut sn_low, mut st_low, mut n_low, mut force) = (0.0, 0.0, 0usize, 0.0);
        for r in 0..t.rows {
            if stage.is_some_and(|s| s[r] != "lower") {
                continue;
            }
            any = true;
            dz = hi[r] - lo[r];
            force += st[r] * dz;
            if 0.5 * (lo[r] + hi[r]) < 0.5 * height {
                sn_low += sn[r];
                st_low += st[r];
                n_low += 1;
            }
            let e = bins
                .entry(bin[r] as i64)
                .or_insert((0.5 * (lo[r] + hi[r]), 0.0, 0.0, 0));
            e.1 += sn[r];
            e.2 += st[r];
            e.3 += 1;
        }
        runs += usize::from(any);
        if n_low > 0 {
            lower_n.push(sn_low / n_low as f64 / unit);
            lower_t.push(st_low / n_low as f64 / unit);
            carry.push(force / (unit * height));
        }
    }
    if bins.is_empty() || lower_n.is_empty() || !(dz > 0.0) || !(height > 0.0) {
        return Ok(None);
    }
    // Consecutive bins inside the column, as (z, normal, tangential) means.
    let prof: Vec<(f64, f64, f64)> = bins
        .values()
        .filter(|b| b.0 < height)
        .map(|&(z, n, t, c)| (z, n / c as f64, t / c as f64))
        .collect();
    let w = ((0.05 * height / dz).round() as usize).max(1) | 1; // odd, ≥ 5 % of H
    if prof.len() < 3 * w {
        return Ok(None);
    }
    let half = w / 2;
    let smooth: Vec<(f64, f64, f64)> = (w..prof.len() - w)
        .map(|i| {
            let win = &prof[i - half..=i + half];
            let k = win.len() as f64;
            (
                prof[i].0,
                win.iter().map(|p| p.1).sum::<f64>() / k,
                win.iter().map(|p| p.2).sum::<f64>() / k,
            )
        })
        .collect();
    let depth = |z: f64| ((height - z) / height).clamp(0.0, 1.0);
    let arg = |key: &dyn Fn(&(f64, f64, f64)) -> f64, most: bool| -> (f64, f64) {
        let p = smooth
            .iter()
            .copied()
            .reduce(|a, b| {
                let better = if most {
                    key(&b) > key(&a)
                } else {
                    key(&b) < key(&a)
                };
                if better { b } else { a }
            })
            .expect("at least one smoothed bin");
        (key(&p), depth(p.0))
    };
    let (normal_max, normal_depth_over_h) = arg(&|p| p.1, true);
    let (tangential_max, tangential_max_depth_over_h) = arg(&|p| p.2, true);
    let (tangential_min, tangential_min_depth_over_h) = arg(&|p| p.2, false);
    let upper = prof
        .iter()
        .filter(|p| p.0 >= 0.5 * height && p.0 <= 0.9 * height);
    let (sn, hyd) = upper.fold((0.0, 0.0), |(a, b), p| {
        (a + p.1, b + rho_g * (height - p.0))
    });
    let (lower_normal, lower_normal_sem) = mean_sem(&lower_n);
    let (lower_tangential, lower_tangential_sem) = mean_sem(&lower_t);
    let (walls_carry, walls_carry_sem) = mean_sem(&carry);
    Ok(Some(WallStress {
        upper_half_over_hydrostatic: sn / hyd,
        lower_normal,
        lower_normal_sem,
        lower_tangential,
        lower_tangential_sem,
        walls_carry,
        walls_carry_sem,
        normal_max,
        normal_depth_over_h,
        tangential_max,
        tangential_max_depth_over_h,
        tangential_min,
        tangential_min_depth_over_h,
        smoothing: w as f64 * dz,
        runs,
    }))
}

/// One cell of a stress map: its centre [cm] and its normal and tangential stress [dyn/cm]
/// (summed over the runs while reading, then their mean).
#[derive(Debug, Clone, Copy)]
struct Cell {
    x: f64,
    z: f64,
    normal: f64,
    tangential: f64,
    runs: usize,
}

/// The seed-averaged stress map of the points in `dirs` (their `stress_field.parquet`, rows of
/// the `lower` stage) and where it peaks; None when no point wrote one.
pub fn internal_stress(
    dirs: &[&Path],
    width: f64,
    height: f64,
) -> crate::Result<Option<InternalStress>> {
    let mut cells: BTreeMap<(i64, i64), Cell> = BTreeMap::new();
    // Each run's own map, for the spread of the maxima over the runs.
    let mut own_maps: Vec<BTreeMap<(i64, i64), Cell>> = Vec::new();
    let mut runs = 0;
    for d in dirs {
        let path = d.join("stress_field.parquet");
        if !path.is_file() {
            continue;
        }
        let t = table::read(&path)?;
        let (i, j) = (t.f("i", &path)?, t.f("j", &path)?);
        let (x, z) = (t.f("x", &path)?, t.f("z", &path)?);
        let (sxx, szz) = (t.f("sxx", &path)?, t.f("szz", &path)?);
        let (sxz, szx) = (t.f("sxz", &path)?, t.f("szx", &path)?);
        let stage = t.text.get("stage");
        let mut own: BTreeMap<(i64, i64), Cell> = BTreeMap::new();
        for r in 0..t.rows {
            if stage.is_some_and(|s| s[r] != "lower") {
                continue;
            }
            let e = own.entry((i[r] as i64, j[r] as i64)).or_insert(Cell {
                x: x[r],
                z: z[r],
                normal: 0.0,
                tangential: 0.0,
                runs: 0,
            });
            e.normal += 0.5 * (sxx[r] + szz[r]);
            e.tangential += 0.5 * (sxz[r] + szx[r]);
            e.runs += 1;
        }
        if own.is_empty() {
            continue;
        }
        runs += 1;
        for (k, c) in &own {
            let e = cells.entry(*k).or_insert(Cell {
                normal: 0.0,
                tangential: 0.0,
                runs: 0,
                ..*c
            });
            e.normal += c.normal;
            e.tangential += c.tangential;
            e.runs += c.runs;
        }
        own_maps.push(own);
    }
    if cells.is_empty() {
        return Ok(None);
    }
    // Only the cells inside the column (the map's grid reaches above the free surface).
    let dz = {
        let mut zs: Vec<f64> = cells.values().map(|c| c.z).collect();
        zs.sort_by(f64::total_cmp);
        zs.dedup();
        if zs.len() > 1 { zs[1] - zs[0] } else { width }
    };
    let mean: BTreeMap<(i64, i64), Cell> = cells
        .into_iter()
        .filter(|(_, c)| c.z <= height + dz)
        .map(|(k, c)| {
            let n = c.runs as f64;
            (
                k,
                Cell {
                    normal: c.normal / n,
                    tangential: c.tangential / n,
                    ..c
                },
            )
        })
        .collect();
    // Each run's largest |cell| inside the column, normal and tangential.
    let run_maxima = |val: &dyn Fn(&Cell) -> f64| -> Vec<f64> {
        own_maps
            .iter()
            .map(|m| {
                m.values()
                    .filter(|c| c.z <= height + dz)
                    .map(|c| (val(c) / c.runs as f64).abs())
                    .fold(0.0, f64::max)
            })
            .collect()
    };
    let peak = |val: &dyn Fn(&Cell) -> f64| -> Peak {
        let max = mean.values().map(|c| val(c).abs()).fold(0.0, f64::max);
        // The 3 × 3-cell box mean of |value| at each cell; its argmax.
        let mut best = (f64::NEG_INFINITY, 0.0, 0.0);
        for (&(i, j), c) in &mean {
            let (mut s, mut n) = (0.0, 0);
            for di in -1..=1 {
                for dj in -1..=1 {
                    if let Some(o) = mean.get(&(i + di, j + dj)) {
                        s += val(o);
                        n += 1;
                    }
                }
            }
            let m = (s / n as f64).abs();
            if m > best.0 {
                best = (m, c.x, c.z);
            }
        }
        Peak {
            max,
            x_over_l: best.1 / width,
            depth_over_h: ((height - best.2) / height).clamp(0.0, 1.0),
        }
    };
    let quintile = |q: usize| -> Quintile {
        let band = |c: &&Cell| {
            c.z >= height * q as f64 / 5.0 && (c.z < height * (q + 1) as f64 / 5.0 || q == 4)
        };
        let avg = |f: &dyn Fn(&Cell) -> Option<f64>| -> f64 {
            let v: Vec<f64> = mean.values().filter(band).filter_map(f).collect();
            v.iter().sum::<f64>() / v.len() as f64
        };
        let centre = |c: &Cell| (c.x - 0.5 * width).abs() < 0.1 * width;
        Quintile {
            centre_over_mean: avg(&|c| centre(c).then_some(c.normal)) / avg(&|c| Some(c.normal)),
            tangential_left: avg(&|c| (c.x < 0.5 * width).then_some(c.tangential)),
            tangential_right: avg(&|c| (c.x > 0.5 * width).then_some(c.tangential)),
        }
    };
    Ok(Some(InternalStress {
        normal: peak(&|c| c.normal),
        tangential: peak(&|c| c.tangential),
        normal_max_runs: run_maxima(&|c| c.normal),
        tangential_max_runs: run_maxima(&|c| c.tangential),
        quintiles: [0, 1, 2, 3, 4].map(quintile),
        runs,
    }))
}

/// The tallest columns as `silo fit` prints them.
pub fn text(cols: &[TallestColumn]) -> String {
    use std::fmt::Write as _;
    let mut o = String::from(
        "tallest column of each series (σ_zz / ρ_b g H: 1 = hydrostatic; internal stress: stress_field.parquet, lower stage, runs averaged; each run's: the lowest and highest of the runs' own map maxima; peak at: the 3 × 3-cell smoothed map's maximum, x/L across, depth below the top / H):\n",
    );
    let w = cols
        .iter()
        .map(|c| c.label.chars().count())
        .max()
        .unwrap_or(6);
    let _ = writeln!(
        o,
        "{:<w$}  {:>6}  {:>4}  {:>7}  {:>5}  {:>7}  {:>20}  {:>15}  {:>13}  {:>15}  {:>11}  {:>13}  {:>15}  {:>11}",
        "series",
        "N",
        "runs",
        "H [cm]",
        "H/L",
        "R_ave/L",
        "σ_zz [dyn/cm]",
        "σ_zz/(ρ_b g H)",
        "normal max",
        "each run's",
        "at x/L, d/H",
        "tangent. max",
        "each run's",
        "at x/L, d/H",
    );
    let range = |v: &[f64]| -> String {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        match v.len() {
            0 => "—".into(),
            1 => format!("{lo:.2e}"),
            _ => format!("{lo:.2e}–{hi:.2e}"),
        }
    };
    let pm = |m: f64, s: f64, p: usize| {
        if s.is_finite() {
            format!("{m:.p$} ± {s:.p$}")
        } else {
            format!("{m:.p$}")
        }
    };
    for c in cols {
        let stress = if c.base_stress_sem.is_finite() {
            format!("{:.4e} ± {:.1e}", c.base_stress, c.base_stress_sem)
        } else {
            format!("{:.4e}", c.base_stress)
        };
        let (nm, nr, na, tm, tr, ta) = match &c.internal {
            Some(i) => (
                format!("{:.3e}", i.normal.max),
                range(&i.normal_max_runs),
                format!("{:.2}, {:.2}", i.normal.x_over_l, i.normal.depth_over_h),
                format!("{:.3e}", i.tangential.max),
                range(&i.tangential_max_runs),
                format!(
                    "{:.2}, {:.2}",
                    i.tangential.x_over_l, i.tangential.depth_over_h
                ),
            ),
            None => {
                let d = || "—".to_string();
                (d(), d(), d(), d(), d(), d())
            }
        };
        let _ = writeln!(
            o,
            "{:<w$}  {:>6}  {:>4}  {:>7.1}  {:>5.2}  {:>7.4}  {:>20}  {:>15}  {:>13}  {:>15}  {:>11}  {:>13}  {:>15}  {:>11}",
            c.label,
            c.grains,
            c.runs,
            c.height,
            c.height / c.width,
            c.radius_mean / c.width,
            stress,
            pm(c.hydrostatic, c.hydrostatic_sem, 3),
            nm,
            nr,
            na,
            tm,
            tr,
            ta,
        );
    }
    if cols.iter().any(|c| c.internal.is_some()) {
        o.push_str(
            "across the width of the tallest column, per fifth of its height (stress_field.parquet): normal stress of the middle fifth of the width / the width's mean (1: flat); tangential stress of the left half | right half [dyn/cm]:\n",
        );
        let _ = writeln!(
            o,
            "{:<w$}  {:>6}  {:>31}  tangential left | right, bottom → top",
            "series", "N", "centre/mean, bottom → top",
        );
        for c in cols {
            let Some(i) = &c.internal else { continue };
            let centre: Vec<String> = i
                .quintiles
                .iter()
                .map(|q| format!("{:.2}", q.centre_over_mean))
                .collect();
            let tang: Vec<String> = i
                .quintiles
                .iter()
                .map(|q| format!("{:+.1e} | {:+.1e}", q.tangential_left, q.tangential_right))
                .collect();
            let _ = writeln!(
                o,
                "{:<w$}  {:>6}  {:>31}  {}",
                c.label,
                c.grains,
                centre.join(" "),
                tang.join("  "),
            );
        }
    }
    if cols.iter().any(|c| c.walls.is_some()) {
        o.push_str(
            "walls of the tallest column (wall_profile.parquet, lower stage, both walls and the runs averaged, a running mean over 5 % of H, the 5 % next to base and top left out; upper/hydro.: Σ σ_n / Σ ρ_b g (H − z) over z/H 0.5–0.9, 1 = hydrostatic; at: depth below the top / H; lower σ_n, σ_t: the mean over z < H/2 [ρ_b g L], ± over the runs; walls carry: Σ σ_t Δz / ρ_b g H L, the share of the weight on the walls over the whole lowering):\n",
        );
        let _ = writeln!(
            o,
            "{:<w$}  {:>6}  {:>4}  {:>9}  {:>12}  {:>11}  {:>5}  {:>12}  {:>5}  {:>12}  {:>5}  {:>13}  {:>13}  {:>15}",
            "series",
            "N",
            "runs",
            "mean [cm]",
            "upper/hydro.",
            "normal max",
            "at",
            "tangent. max",
            "at",
            "tangent. min",
            "at",
            "lower σ_n",
            "lower σ_t",
            "walls carry",
        );
        for c in cols {
            let Some(s) = &c.walls else { continue };
            let _ = writeln!(
                o,
                "{:<w$}  {:>6}  {:>4}  {:>9.1}  {:>12.2}  {:>11.3e}  {:>5.2}  {:>12.3e}  {:>5.2}  {:>12.3e}  {:>5.2}  {:>13}  {:>13}  {:>15}",
                c.label,
                c.grains,
                s.runs,
                s.smoothing,
                s.upper_half_over_hydrostatic,
                s.normal_max,
                s.normal_depth_over_h,
                s.tangential_max,
                s.tangential_max_depth_over_h,
                s.tangential_min,
                s.tangential_min_depth_over_h,
                pm(s.lower_normal, s.lower_normal_sem, 2),
                pm(s.lower_tangential, s.lower_tangential_sem, 2),
                pm(s.walls_carry, s.walls_carry_sem, 3),
            );
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(grains: usize, seed: u64, h: f64, sigma: f64) -> PointRow {
        PointRow {
            experiment: "e".into(),
            coords: vec![("grains.count".into(), grains as f64)],
            seed,
            grains,
            width: 20.0,
            friction: 0.6,
            wall_friction: 0.6,
            radius_mean: 0.5,
            radius_half_width: 0.1,
            gravity: 981.0,
            base_stress: sigma,
            column_height: h,
            bulk_density: 3.2,
            mass: 0.0,
            status: "completed".into(),
            base_stress_samples: 100,
            source: String::new(),
            dataset: String::new(),
        }
    }

    /// A column whose base carries its whole weight reads 1 (hydrostatic); the ratio is taken
    /// per run and averaged, over the tallest runs only.
    #[test]
    fn hydrostatic_ratio_of_the_tallest_runs() {
        let rho_g_h = 3.2 * 981.0 * 100.0;
        let rows = [
            row(1000, 1, 50.0, 1.0),
            row(2000, 1, 100.0, rho_g_h),
            row(2000, 2, 100.0, 0.5 * rho_g_h),
        ];
        let refs: Vec<&PointRow> = rows.iter().collect();
        let c = tallest("e", &refs, &|_| {}).unwrap();
        assert_eq!((c.grains, c.runs), (2000, 2));
        assert!((c.hydrostatic - 0.75).abs() < 1e-12, "{}", c.hydrostatic);
        assert!((c.hydrostatic_sem - 0.25).abs() < 1e-12);
        assert!(c.internal.is_none() && c.walls.is_none());
        let t = text(&[c]);
        assert!(t.contains("0.750 ± 0.250"));
        assert!(!t.contains("walls of the tallest"), "{t}");
    }

    /// A map with one smooth bump (normal) and an antisymmetric pair (tangential): the peaks are
    /// found where they were put, to within a cell, and the cell maxima are the bumps' heights;
    /// the rows of other stages and the cells above the column are left out.
    #[test]
    fn internal_stress_peaks_where_the_bump_is() {
        use crate::table::{Column, write};
        let dir = std::env::temp_dir().join(format!("silo-column-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (l, h, d) = (60.0, 300.0, 3.0); // width, column height, cell size [cm]
        let (mut st, mut ci, mut cj, mut cx, mut cz) = (vec![], vec![], vec![], vec![], vec![]);
        let (mut sxx, mut szz, mut sxz, mut szx) = (vec![], vec![], vec![], vec![]);
        for stage in ["settle", "lower"] {
            for i in 0..20 {
                for j in 0..110 {
                    let (x, z) = ((i as f64 + 0.5) * d, (j as f64 + 0.5) * d);
                    let bump = |x0: f64, z0: f64| {
                        (-((x - x0).powi(2) + (z - z0).powi(2)) / (2.0 * 6.0f64.powi(2))).exp()
                    };
                    // normal peak at the centre, depth 2/3 (z = H/3); tangential ±, near the walls.
                    let n = 1e6 * bump(30.0, 100.0) + 1e5;
                    let t = 4e5 * (bump(10.5, 40.5) - bump(49.5, 40.5));
                    let junk = if stage == "settle" || z > h + 2.0 * d {
                        1e9
                    } else {
                        0.0
                    };
                    st.push(stage.to_string());
                    ci.push(i as f64);
                    cj.push(j as f64);
                    cx.push(x);
                    cz.push(z);
                    sxx.push(n + junk);
                    szz.push(n + junk);
                    sxz.push(t + junk);
                    szx.push(t + junk);
                }
            }
        }
        write(
            &dir.join("stress_field.parquet"),
            vec![
                Column::Str("stage", st),
                Column::F64("i", "", ci),
                Column::F64("j", "", cj),
                Column::F64("x", "cm", cx),
                Column::F64("z", "cm", cz),
                Column::F64("sxx", "dyn/cm", sxx),
                Column::F64("sxz", "dyn/cm", sxz),
                Column::F64("szx", "dyn/cm", szx),
                Column::F64("szz", "dyn/cm", szz),
            ],
        )
        .unwrap();
        let s = internal_stress(&[dir.as_path()], l, h).unwrap().unwrap();
        // A second run: the same map, every stress doubled. The mean map is 1.5× the first,
        // the runs' own maxima 1× and 2×.
        let dir2 = dir.with_extension("second");
        std::fs::create_dir_all(&dir2).unwrap();
        let t = crate::table::read(&dir.join("stress_field.parquet")).unwrap();
        let num = |n: &'static str, unit: &'static str, k: f64| {
            Column::F64(n, unit, t.num[n].iter().map(|v| k * v).collect())
        };
        write(
            &dir2.join("stress_field.parquet"),
            vec![
                Column::Str("stage", t.text["stage"].clone()),
                num("i", "", 1.0),
                num("j", "", 1.0),
                num("x", "cm", 1.0),
                num("z", "cm", 1.0),
                num("sxx", "dyn/cm", 2.0),
                num("sxz", "dyn/cm", 2.0),
                num("szx", "dyn/cm", 2.0),
                num("szz", "dyn/cm", 2.0),
            ],
        )
        .unwrap();
        let two = internal_stress(&[dir.as_path(), dir2.as_path()], l, h)
            .unwrap()
            .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&dir2);
        assert_eq!(two.runs, 2);
        assert!((two.normal.max - 1.5 * s.normal.max).abs() < 1e-6 * s.normal.max);
        assert_eq!(two.normal_max_runs, vec![s.normal.max, 2.0 * s.normal.max]);
        assert_eq!(
            two.tangential_max_runs,
            vec![s.tangential.max, 2.0 * s.tangential.max]
        );
        // (the bump is symmetric about the centre: either of its two middle cells may win.)
        assert!((two.normal.x_over_l - 0.5).abs() <= d / l, "{two:?}");
        assert_eq!(two.normal.depth_over_h, s.normal.depth_over_h);
        assert_eq!(s.runs, 1);
        // The bump's centre cell is at x = 28.5 or 31.5, z = 100.5: its value 1e6·e^(−0.0625…)+1e5.
        assert!(
            (s.normal.max - 1.0e6 * (-(1.5f64.powi(2) + 0.5f64.powi(2)) / 72.0).exp() - 1e5).abs()
                < 1.0,
            "{s:?}"
        );
        assert!((s.normal.x_over_l - 0.5).abs() <= d / l, "{s:?}");
        assert!((s.normal.depth_over_h - 2.0 / 3.0).abs() <= d / h, "{s:?}");
        assert!((s.tangential.max - 4e5).abs() < 4e5 * 1e-3, "{s:?}");
        // One run: its own maxima are the mean map's.
        assert_eq!(s.normal_max_runs, vec![s.normal.max]);
        assert_eq!(s.tangential_max_runs, vec![s.tangential.max]);
        assert!(
            s.tangential.depth_over_h > 0.8 && s.tangential.depth_over_h < 0.9,
            "{s:?}"
        );
        let near_wall = s.tangential.x_over_l < 0.25 || s.tangential.x_over_l > 0.75;
        assert!(near_wall, "{s:?}");
        // Quintiles (H/5 = 60 cm): the normal bump (z = 100) lies in the second, where the
        // middle fifth of the width reads above the mean; in the fourth and fifth the map is
        // flat (1e5 and the bump's far tail); the tangential pair (z = 40.5) is in the first,
        // + on the left, − on the right, by symmetry equal and opposite.
        let q = s.quintiles;
        assert!(q[1].centre_over_mean > 1.5, "{q:?}");
        assert!((q[4].centre_over_mean - 1.0).abs() < 1e-6, "{q:?}");
        assert!(
            q[0].tangential_left > 1e4 && q[0].tangential_right < -1e4,
            "{q:?}"
        );
        assert!((q[0].tangential_left + q[0].tangential_right).abs() < 1e-6 * q[0].tangential_left);
        assert!(q[4].tangential_left.abs() < 1.0, "{q:?}");
    }

    /// A wall profile with a normal-stress bump at depth 2/3, a tangential stress largest at
    /// depth 0.8 and negative at depth 0.2, 1 cm bins, two walls (the right one's values the
    /// left's plus and minus a constant, which the wall mean cancels), spikes in the base
    /// corner and at the top (left out), and other stages' rows (ignored): every extreme is
    /// found where it was put, within the running mean's half-length, with its smoothed value.
    #[test]
    fn wall_extremes_where_they_were_put() {
        use crate::table::{Column, write};
        let dir = std::env::temp_dir().join(format!("silo-walls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let h = 400.0;
        let bump = |z: f64, z0: f64, s: f64| (-(z - z0).powi(2) / (2.0 * s * s)).exp();
        let (mut st, mut wall, mut bin, mut lo, mut hi, mut sn, mut tg) =
            (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
        for stage in ["settle", "lower"] {
            for (side, off) in [("left", 1e4), ("right", -1e4)] {
                for b in 0..410 {
                    let z = b as f64 + 0.5;
                    let junk = if stage == "settle" { 1e9 } else { 0.0 };
                    let spike = if b == 0 || b > 395 { 1e8 } else { 0.0 };
                    st.push(stage.to_string());
                    wall.push(side.to_string());
                    bin.push(b as f64);
                    lo.push(b as f64);
                    hi.push(b as f64 + 1.0);
                    // depth 2/3 ↔ z = H/3; depth 0.8 ↔ z = 80; depth 0.2 ↔ z = 320.
                    sn.push(5e5 * bump(z, h / 3.0, 40.0) + 1e5 + off + junk + spike);
                    tg.push(
                        2e5 * bump(z, 80.0, 20.0) - 5e4 * bump(z, 320.0, 20.0) + off + junk + spike,
                    );
                }
            }
        }
        write(
            &dir.join("wall_profile.parquet"),
            vec![
                Column::Str("stage", st),
                Column::Str("wall", wall),
                Column::F64("bin", "", bin),
                Column::F64("z_low", "cm", lo),
                Column::F64("z_high", "cm", hi),
                Column::F64("normal_stress", "dyn/cm", sn),
                Column::F64("tangential_stress", "dyn/cm", tg),
            ],
        )
        .unwrap();
        let rho_g = 3.2 * 981.0;
        let s = wall_stress(&[dir.as_path()], h, 20.0, rho_g)
            .unwrap()
            .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!((s.runs, s.smoothing), (1, 21.0), "{s:?}");
        let tol = 0.5 * s.smoothing / h;
        assert!((s.normal_depth_over_h - 2.0 / 3.0).abs() <= tol, "{s:?}");
        assert!((s.tangential_max_depth_over_h - 0.8).abs() <= tol, "{s:?}");
        assert!((s.tangential_min_depth_over_h - 0.2).abs() <= tol, "{s:?}");
        // A 21-bin mean of a Gaussian of σ = 40 (20) bins at its top: ≈ 0.989 (0.957) of it.
        assert!(
            (s.normal_max - 1e5 - 5e5 * 0.989).abs() < 5e5 * 0.005,
            "{s:?}"
        );
        assert!((s.tangential_max - 2e5 * 0.957).abs() < 2e5 * 0.01, "{s:?}");
        assert!((s.tangential_min + 5e4 * 0.957).abs() < 5e4 * 0.01, "{s:?}");
        // No profile: none.
        assert!(wall_stress(&[], h, 20.0, rho_g).unwrap().is_none());
        // A wall pressing at 0.8 of hydrostatic in its upper half reads 0.8 there; two runs
        // pressing 7e5 and 9e5 dyn/cm below mid-height and rubbing 3e4 dyn/cm there (nothing
        // above) read their mean ± standard error in ρ_b g L, and the walls carry
        // 3e4 × 50 cm / (ρ_b g H L) of the weight; a column of too few bins to smooth and trim
        // reads none.
        let (width, hh) = (20.0, 100.0);
        let other = dir.with_extension("second");
        for (d, lower) in [(&dir, 7e5), (&other, 9e5)] {
            std::fs::create_dir_all(d).unwrap();
            let (mut z0, mut z1, mut n, mut t) = (vec![], vec![], vec![], vec![]);
            for b in 0..100 {
                let z = b as f64 + 0.5;
                z0.push(b as f64);
                z1.push(b as f64 + 1.0);
                n.push(if z > 50.0 {
                    0.8 * rho_g * (hh - z)
                } else {
                    lower
                });
                t.push(if z > 50.0 { 0.0 } else { 3e4 });
            }
            let k = z0.len();
            write(
                &d.join("wall_profile.parquet"),
                vec![
                    Column::Str("stage", vec!["lower".to_string(); k]),
                    Column::F64("bin", "", (0..k).map(|b| b as f64).collect()),
                    Column::F64("z_low", "cm", z0),
                    Column::F64("z_high", "cm", z1),
                    Column::F64("normal_stress", "dyn/cm", n),
                    Column::F64("tangential_stress", "dyn/cm", t),
                ],
            )
            .unwrap();
        }
        let s = wall_stress(&[dir.as_path(), other.as_path()], hh, width, rho_g)
            .unwrap()
            .unwrap();
        let _ = std::fs::remove_dir_all(&other);
        let unit = rho_g * width;
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
        assert_eq!(s.runs, 2, "{s:?}");
        assert!(close(s.upper_half_over_hydrostatic, 0.8), "{s:?}");
        assert!(close(s.lower_normal, 8e5 / unit), "{s:?}");
        assert!(close(s.lower_normal_sem, 1e5 / unit), "{s:?}");
        assert!(close(s.lower_tangential, 3e4 / unit), "{s:?}");
        assert!(s.lower_tangential_sem.abs() < 1e-12, "{s:?}");
        assert!(close(s.walls_carry, 3e4 * 50.0 / (unit * hh)), "{s:?}");
        let one = wall_stress(&[dir.as_path()], hh, width, rho_g)
            .unwrap()
            .unwrap();
        assert!(close(one.lower_normal, 7e5 / unit) && one.lower_normal_sem.is_nan());
        assert!(
            wall_stress(&[dir.as_path()], 2.0, width, rho_g)
                .unwrap()
                .is_none()
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
