//! The tallest column of each series: how close its base is to hydrostatic (σ_zz / ρ_b g H,
//! the paper's §IV.D remark that below R_ave/L ≈ 0.008 Janssen's model loses relevance), and
//! where its internal stress peaks (fig. 8: the paper's maxima, and "the maximum normal stress
//! appears at the center … around a depth of ~2/3 z").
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

/// The internal stress of the tallest column (`stress_field.parquet`, lower stage).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct InternalStress {
    /// (σ_xx + σ_zz) / 2.
    pub normal: Peak,
    /// (σ_xz + σ_zx) / 2, by |value|.
    pub tangential: Peak,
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
    })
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
        let mut any = false;
        for r in 0..t.rows {
            if stage.is_some_and(|s| s[r] != "lower") {
                continue;
            }
            any = true;
            let e = cells.entry((i[r] as i64, j[r] as i64)).or_insert(Cell {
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
        runs += usize::from(any);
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
    Ok(Some(InternalStress {
        normal: peak(&|c| c.normal),
        tangential: peak(&|c| c.tangential),
        runs,
    }))
}

/// The tallest columns as `silo fit` prints them.
pub fn text(cols: &[TallestColumn]) -> String {
    use std::fmt::Write as _;
    let mut o = String::from(
        "tallest column of each series (σ_zz / ρ_b g H: 1 = hydrostatic; internal stress: stress_field.parquet, lower stage, runs averaged; peak at: the 3 × 3-cell smoothed map's maximum, x/L across, depth below the top / H):\n",
    );
    let w = cols
        .iter()
        .map(|c| c.label.chars().count())
        .max()
        .unwrap_or(6);
    let _ = writeln!(
        o,
        "{:<w$}  {:>6}  {:>4}  {:>7}  {:>5}  {:>7}  {:>20}  {:>15}  {:>13}  {:>11}  {:>13}  {:>11}",
        "series",
        "N",
        "runs",
        "H [cm]",
        "H/L",
        "R_ave/L",
        "σ_zz [dyn/cm]",
        "σ_zz/(ρ_b g H)",
        "normal max",
        "at x/L, d/H",
        "tangent. max",
        "at x/L, d/H",
    );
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
        let (nm, na, tm, ta) = match &c.internal {
            Some(i) => (
                format!("{:.3e}", i.normal.max),
                format!("{:.2}, {:.2}", i.normal.x_over_l, i.normal.depth_over_h),
                format!("{:.3e}", i.tangential.max),
                format!(
                    "{:.2}, {:.2}",
                    i.tangential.x_over_l, i.tangential.depth_over_h
                ),
            ),
            None => ("—".into(), "—".into(), "—".into(), "—".into()),
        };
        let _ = writeln!(
            o,
            "{:<w$}  {:>6}  {:>4}  {:>7.1}  {:>5.2}  {:>7.4}  {:>20}  {:>15}  {:>13}  {:>11}  {:>13}  {:>11}",
            c.label,
            c.grains,
            c.runs,
            c.height,
            c.height / c.width,
            c.radius_mean / c.width,
            stress,
            pm(c.hydrostatic, c.hydrostatic_sem, 3),
            nm,
            na,
            tm,
            ta,
        );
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
        assert!(c.internal.is_none());
        assert!(text(&[c]).contains("0.750 ± 0.250"));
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
        let _ = std::fs::remove_dir_all(&dir);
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
        assert!(
            s.tangential.depth_over_h > 0.8 && s.tangential.depth_over_h < 0.9,
            "{s:?}"
        );
        let near_wall = s.tangential.x_over_l < 0.25 || s.tangential.x_over_l > 0.75;
        assert!(near_wall, "{s:?}");
    }
}
