//! How far the grain–wall friction is mobilised during the lowering (paper §V): Janssen's model
//! assumes every wall contact at the Coulomb limit, F_t = μ_w F_n, carrying weight (upwards). The
//! paper argues that the slow descent of the base keeps the walls close to that limit. Measured
//! here from the per-contact side-wall forces that the `wall_force_distribution` probe writes to
//! `wall_forces.parquet` (docs/outputs.md: `tangential` is the z-component of the wall's force on
//! the grain, > 0 carries weight; `normal` ≥ 0), on the rows of the `lower` stages.
//!
//! For each contact m = F_t / (μ_w F_n) ∈ [−1, 1]; the figures per point and per height band:
//! - `signed` = Σ F_t / Σ μ_w F_n: the weight the walls carry over what full mobilisation would
//!   carry (1 in Janssen's model) — the number that sets the K a fit reads;
//! - `absolute` = Σ |F_t| / Σ μ_w F_n (force-weighted |m|);
//! - `median` of |m| over contacts, `at_limit` the fraction with |m| ≥ [`AT_LIMIT`], `downward`
//!   the fraction with F_t < 0 (contacts that push the column down).

use crate::Result;
use crate::table::Column;
use std::path::Path;

/// |m| at or above this counts as at the Coulomb limit (the cap rules hold |ζ| at μ f_n/k_s; the
/// damping-free tangential force then sits at the limit to rounding, 1 − 1e-9, while a contact
/// that slips intermittently passes below it: 0.98 keeps both readings of "at the limit").
pub const AT_LIMIT: f64 = 0.98;

/// The height bands of a point: quintiles of the column height H (z/H in [0, 0.2), …, [0.8, 1]).
pub const BANDS: usize = 5;

/// Mobilisation figures of a set of wall contacts.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Mobilisation {
    /// Contacts × samples counted.
    pub contacts: usize,
    /// Σ F_t / Σ μ_w F_n.
    pub signed: f64,
    /// Σ |F_t| / Σ μ_w F_n.
    pub absolute: f64,
    /// Median |F_t| / (μ_w F_n).
    pub median: f64,
    /// Fraction of contacts with |m| ≥ [`AT_LIMIT`].
    pub at_limit: f64,
    /// Fraction of contacts with F_t < 0.
    pub downward: f64,
}

impl Mobilisation {
    /// The figures of contacts given as (F_n, F_t) pairs [dyn], μ_w > 0. Contacts with F_n ≤ 0
    /// carry no friction and are left out. NaN figures when none is left.
    pub fn of(contacts: &[(f64, f64)], mu_w: f64) -> Mobilisation {
        let c: Vec<(f64, f64)> = contacts
            .iter()
            .copied()
            .filter(|&(n, t)| n > 0.0 && t.is_finite())
            .collect();
        if c.is_empty() || !(mu_w > 0.0) {
            return Mobilisation {
                contacts: c.len(),
                signed: f64::NAN,
                absolute: f64::NAN,
                median: f64::NAN,
                at_limit: f64::NAN,
                downward: f64::NAN,
            };
        }
        let n = c.len() as f64;
        let cap: f64 = c.iter().map(|&(fn_, _)| mu_w * fn_).sum();
        let mut m: Vec<f64> = c.iter().map(|&(fn_, ft)| ft.abs() / (mu_w * fn_)).collect();
        m.sort_by(f64::total_cmp);
        let median = if m.len() % 2 == 1 {
            m[m.len() / 2]
        } else {
            0.5 * (m[m.len() / 2 - 1] + m[m.len() / 2])
        };
        Mobilisation {
            contacts: c.len(),
            signed: c.iter().map(|&(_, t)| t).sum::<f64>() / cap,
            absolute: c.iter().map(|&(_, t)| t.abs()).sum::<f64>() / cap,
            median,
            at_limit: m.iter().filter(|&&x| x >= AT_LIMIT).count() as f64 / n,
            downward: c.iter().filter(|&&(_, t)| t < 0.0).count() as f64 / n,
        }
    }
}

/// One point's mobilisation over its lowering: all side-wall contacts, each height band, and the
/// first and second half of the lowering (in samples' time order).
#[derive(Debug, Clone, serde::Serialize)]
pub struct PointMobilisation {
    /// The point's folder.
    pub dir: String,
    /// μ_w.
    pub wall_friction: f64,
    /// Column height H used for the bands [cm].
    pub height: f64,
    /// Samples (probe steps) in the lowering.
    pub samples: usize,
    /// All side-wall contacts of the lowering.
    pub all: Mobilisation,
    /// By band of z/H, bottom first.
    pub bands: Vec<Mobilisation>,
    /// The first half of the lowering's samples.
    pub early: Mobilisation,
    /// The second half (the window σ_zz is averaged over).
    pub late: Mobilisation,
}

/// Reads `dir/wall_forces.parquet` (rows of the `lower` stages of the manifest's plan; every row
/// without a manifest) for a point of wall friction `mu_w` and column height `height` [cm].
/// `None` when the point has no such table or no lowering rows.
pub fn for_point(dir: &Path, mu_w: f64, height: f64) -> Result<Option<PointMobilisation>> {
    let path = dir.join("wall_forces.parquet");
    if !path.is_file() {
        return Ok(None);
    }
    let t = crate::table::read(&path)?;
    let (step, stage, wall) = (
        t.f("step", &path)?,
        t.s("stage", &path)?,
        t.s("wall", &path)?,
    );
    let (pos, fnorm, ftan) = (
        t.f("position", &path)?,
        t.f("normal", &path)?,
        t.f("tangential", &path)?,
    );
    let lower = lower_stages(dir);
    let rows: Vec<usize> = (0..t.rows)
        .filter(|&i| wall[i] != "base" && (lower.is_empty() || lower.contains(&stage[i])))
        .collect();
    if rows.is_empty() {
        return Ok(None);
    }
    let mut steps: Vec<f64> = rows.iter().map(|&i| step[i]).collect();
    steps.sort_by(f64::total_cmp);
    steps.dedup();
    let mid = steps[steps.len() / 2];
    let pair = |i: usize| (fnorm[i], ftan[i]);
    let all: Vec<(f64, f64)> = rows.iter().map(|&i| pair(i)).collect();
    let band_of = |i: usize| {
        let b = (pos[i] / height * BANDS as f64).floor();
        if b.is_finite() {
            (b.max(0.0) as usize).min(BANDS - 1)
        } else {
            0
        }
    };
    let bands = (0..BANDS)
        .map(|b| {
            let c: Vec<(f64, f64)> = rows
                .iter()
                .filter(|&&i| band_of(i) == b)
                .map(|&i| pair(i))
                .collect();
            Mobilisation::of(&c, mu_w)
        })
        .collect();
    let half = |late: bool| {
        let c: Vec<(f64, f64)> = rows
            .iter()
            .filter(|&&i| (step[i] >= mid) == late)
            .map(|&i| pair(i))
            .collect();
        Mobilisation::of(&c, mu_w)
    };
    Ok(Some(PointMobilisation {
        dir: dir.display().to_string(),
        wall_friction: mu_w,
        height,
        samples: steps.len(),
        all: Mobilisation::of(&all, mu_w),
        bands,
        early: half(false),
        late: half(true),
    }))
}

/// The names of the stages of kind `lower` in `dir/manifest.json`'s plan (empty without one).
pub fn lower_stages(dir: &Path) -> Vec<String> {
    std::fs::read(dir.join("manifest.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
        .and_then(|m| {
            m["plan"]["stages"].as_array().map(|st| {
                st.iter()
                    .filter(|s| s["kind"]["type"] == "lower")
                    .filter_map(|s| s["name"].as_str().map(String::from))
                    .collect()
            })
        })
        .unwrap_or_default()
}

/// A series' mobilisation: its points pooled (every contact of every point weighs the same).
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeriesMobilisation {
    /// The series' label (as in the fit).
    pub label: String,
    /// Points read.
    pub points: usize,
    /// The points (for per-height tables).
    pub per_point: Vec<(f64, PointMobilisation)>,
}

/// Writes `mobilisation.parquet`: one row per series, point (its height-axis value) and part
/// (`all`, `band1` … `band5` bottom to top, `early`, `late`).
pub fn write(path: &Path, series: &[SeriesMobilisation]) -> Result<()> {
    let mut rows: Vec<(String, f64, f64, String, Mobilisation)> = Vec::new();
    for s in series {
        for (axis, p) in &s.per_point {
            rows.push((s.label.clone(), *axis, p.height, "all".into(), p.all));
            for (b, m) in p.bands.iter().enumerate() {
                rows.push((
                    s.label.clone(),
                    *axis,
                    p.height,
                    format!("band{}", b + 1),
                    *m,
                ));
            }
            rows.push((s.label.clone(), *axis, p.height, "early".into(), p.early));
            rows.push((s.label.clone(), *axis, p.height, "late".into(), p.late));
        }
    }
    let f = |n: &'static str, g: &dyn Fn(&Mobilisation) -> f64| {
        Column::F64(n, "", rows.iter().map(|r| g(&r.4)).collect())
    };
    crate::table::write(
        path,
        vec![
            Column::Str("series", rows.iter().map(|r| r.0.clone()).collect()),
            Column::F64("axis", "", rows.iter().map(|r| r.1).collect()),
            Column::F64("height", "cm", rows.iter().map(|r| r.2).collect()),
            Column::Str("part", rows.iter().map(|r| r.3.clone()).collect()),
            Column::F64(
                "contacts",
                "",
                rows.iter().map(|r| r.4.contacts as f64).collect(),
            ),
            f("signed", &|m| m.signed),
            f("absolute", &|m| m.absolute),
            f("median", &|m| m.median),
            f("at_limit", &|m| m.at_limit),
            f("downward", &|m| m.downward),
        ],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Janssen's wall (every contact at +μ F_n) reads 1 in every figure; a wall whose contacts
    /// alternate ±μ F_n carries nothing (signed 0) at full |m|; a half-mobilised wall reads ½.
    #[test]
    fn figures_of_known_walls() {
        let mu = 0.6;
        let full: Vec<(f64, f64)> = (1..=10).map(|k| (k as f64, mu * k as f64)).collect();
        let m = Mobilisation::of(&full, mu);
        assert!((m.signed - 1.0).abs() < 1e-12 && (m.absolute - 1.0).abs() < 1e-12);
        assert_eq!((m.at_limit, m.downward, m.contacts), (1.0, 0.0, 10));
        assert!((m.median - 1.0).abs() < 1e-12);
        let alt: Vec<(f64, f64)> = (0..10)
            .map(|k| (2.0, if k % 2 == 0 { mu * 2.0 } else { -mu * 2.0 }))
            .collect();
        let m = Mobilisation::of(&alt, mu);
        assert!(m.signed.abs() < 1e-12 && (m.absolute - 1.0).abs() < 1e-12);
        assert_eq!(m.downward, 0.5);
        let half: Vec<(f64, f64)> = vec![(1.0, 0.3 * mu), (3.0, 0.5 * 3.0 * mu), (2.0, 0.9 * mu)];
        let m = Mobilisation::of(&half, mu);
        // Σ F_t = 0.18 + 0.9 + 0.54 = 1.62; Σ μ F_n = 3.6
        assert!((m.signed - 1.62 / 3.6).abs() < 1e-12);
        assert!((m.median - 0.45).abs() < 1e-12); // m = 0.3, 0.5, 0.45
        assert_eq!(m.at_limit, 0.0);
        // Contacts without a normal force are not counted; none at all gives NaN.
        let m = Mobilisation::of(&[(0.0, 1.0), (1.0, 0.6)], mu);
        assert_eq!(m.contacts, 1);
        assert!(Mobilisation::of(&[], mu).signed.is_nan());
        assert!(Mobilisation::of(&full, 0.0).signed.is_nan());
    }

    /// A wall_forces.parquet written by hand: bands by z/H, halves by step, base rows and other
    /// stages left out.
    #[test]
    fn point_from_a_table() {
        let dir = std::env::temp_dir().join(format!("silo-mob-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // H = 10 cm; bottom band (z < 2) fully mobilised, top band (z ≥ 8) at −0.5; steps 100 and
        // 200; a base row and a settle row that must not count.
        let mut rows: Vec<(f64, &str, &str, f64, f64, f64)> = Vec::new();
        for step in [100.0, 200.0] {
            rows.push((step, "lower", "left", 1.0, 2.0, 0.6 * 2.0));
            rows.push((step, "lower", "right", 9.0, 1.0, -0.5 * 0.6));
            rows.push((step, "lower", "base", 5.0, 7.0, 0.0));
            rows.push((step, "settle", "left", 5.0, 1.0, 0.0));
        }
        let manifest = serde_json::json!({"plan": {"stages": [
            {"name": "settle", "kind": {"type": "settle"}},
            {"name": "lower", "kind": {"type": "lower"}}]}});
        std::fs::write(dir.join("manifest.json"), manifest.to_string()).unwrap();
        crate::table::write(
            &dir.join("wall_forces.parquet"),
            vec![
                Column::F64("step", "", rows.iter().map(|r| r.0).collect()),
                Column::Str("stage", rows.iter().map(|r| r.1.to_string()).collect()),
                Column::Str("wall", rows.iter().map(|r| r.2.to_string()).collect()),
                Column::F64("position", "cm", rows.iter().map(|r| r.3).collect()),
                Column::F64("normal", "dyn", rows.iter().map(|r| r.4).collect()),
                Column::F64("tangential", "dyn", rows.iter().map(|r| r.5).collect()),
            ],
        )
        .unwrap();
        let p = for_point(&dir, 0.6, 10.0).unwrap().unwrap();
        assert_eq!((p.samples, p.all.contacts), (2, 4));
        assert!((p.bands[0].signed - 1.0).abs() < 1e-12);
        assert!((p.bands[4].signed + 0.5).abs() < 1e-12);
        assert_eq!(p.bands[2].contacts, 0);
        // Σ F_t = 2 × (1.2 − 0.3) = 1.8; Σ μ F_n = 2 × 0.6 × 3 = 3.6
        assert!((p.all.signed - 0.5).abs() < 1e-12);
        assert_eq!((p.early.contacts, p.late.contacts), (2, 2));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
