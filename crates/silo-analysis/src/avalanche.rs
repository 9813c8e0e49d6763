//! Internal avalanches in the wall-force series of a lowering stage (paper fig. 2, §IV): an
//! event is a sharp drop of the base normal force together with a rise of the wall tangential
//! forces (the walls take the weight the base loses).
//!
//! Detector: with the change over a window of `window` samples, d_b(i) = F_b(i) − F_b(i − w)
//! and d_w(i) = F_w(i) − F_w(i − w) (F_w = left + right tangential force), each less its running
//! median over ±50 samples (so that a slow drift is not an event), and their robust
//! noise scales σ_b, σ_w (1.4826 × the median absolute deviation over the series), sample i is
//! flagged when d_b(i) < −`threshold`·σ_b. Flagged samples closer than `window` merge into one
//! candidate, which spans from the window start of its first sample to the lowest base force
//! among its flagged samples; it is an avalanche when over that span the wall tangential force
//! rose by more than `wall_threshold`·σ_w.

/// Detector settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Detector {
    /// Window of the change, in samples.
    pub window: usize,
    /// Drop of the base force, in robust standard deviations of its windowed change.
    pub threshold: f64,
    /// Rise of the wall tangential force required at the same time, likewise.
    pub wall_threshold: f64,
}

impl Default for Detector {
    fn default() -> Self {
        Detector {
            window: 5,
            threshold: 6.0,
            wall_threshold: 3.0,
        }
    }
}

/// One detected avalanche.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Event {
    /// Start and end (sample indices into the series).
    pub start: usize,
    /// Last flagged sample.
    pub end: usize,
    /// Start and end times [s].
    pub t_start: f64,
    /// End time [s].
    pub t_end: f64,
    /// Change of the base normal force over the event, F_b(end) − F_b(start) [dyn] (< 0).
    pub d_base: f64,
    /// Change of the wall tangential force, F_w(end) − F_w(start) [dyn] (> 0).
    pub d_wall: f64,
    /// Impulse the walls take beyond their level at the start, Σ (F_w − F_w(start)) Δt [dyn·s].
    pub impulse: f64,
    /// Time since the previous event's start [s] (NaN for the first).
    pub recurrence: f64,
    /// Base height at the start [cm] (NaN when unknown).
    pub base_z: f64,
}

/// Half-width of the running median that removes drifts from the windowed changes [samples].
const TREND: usize = 50;

/// `v` less its running median over ±`half` samples.
fn detrend(v: &[f64], half: usize) -> Vec<f64> {
    let mut buf = Vec::with_capacity(2 * half + 1);
    (0..v.len())
        .map(|i| {
            buf.clear();
            buf.extend_from_slice(&v[i.saturating_sub(half)..(i + half + 1).min(v.len())]);
            buf.sort_by(f64::total_cmp);
            v[i] - buf[buf.len() / 2]
        })
        .collect()
}

fn robust_sigma(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let med = s[s.len() / 2];
    let mut dev: Vec<f64> = s.iter().map(|x| (x - med).abs()).collect();
    dev.sort_by(f64::total_cmp);
    1.4826 * dev[dev.len() / 2]
}

/// Detects events in a series: times `t` [s], base normal force `base` and wall tangential force
/// `wall` [dyn], and optionally the base height `base_z` [cm] per sample.
pub fn detect(
    t: &[f64],
    base: &[f64],
    wall: &[f64],
    base_z: Option<&[f64]>,
    det: &Detector,
) -> Vec<Event> {
    let n = t.len().min(base.len()).min(wall.len());
    let w = det.window.max(1);
    if n <= w + 1 {
        return vec![];
    }
    // Windowed changes, less their running median (a slow drift — the base force relaxing as
    // the base starts to move — is no avalanche).
    let db = detrend(
        &(w..n).map(|i| base[i] - base[i - w]).collect::<Vec<f64>>(),
        TREND,
    );
    let dw = detrend(
        &(w..n).map(|i| wall[i] - wall[i - w]).collect::<Vec<f64>>(),
        TREND,
    );
    let (sb, sw) = (robust_sigma(&db), robust_sigma(&dw));
    // A flat series (no noise at all) still has events if it drops: use a tiny floor.
    let floor = 1e-12 * base.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1e-300);
    let (sb, sw) = (sb.max(floor), sw.max(floor));
    let flagged: Vec<usize> = (0..db.len())
        .filter(|&j| db[j] < -det.threshold * sb)
        .map(|j| j + w)
        .collect();
    let mut events: Vec<Event> = Vec::new();
    let mut k = 0;
    while k < flagged.len() {
        let first = flagged[k];
        let mut last = first;
        while k + 1 < flagged.len() && flagged[k + 1] <= last + w {
            k += 1;
            last = flagged[k];
        }
        k += 1;
        let start = first - w;
        // The event ends where the base force is lowest among its flagged samples.
        let end = (first..=last)
            .min_by(|&a, &b| base[a].total_cmp(&base[b]))
            .unwrap_or(last);
        let impulse = (start + 1..=end)
            .map(|i| (wall[i] - wall[start]) * (t[i] - t[i - 1]))
            .sum();
        if !(wall[end] - wall[start] > det.wall_threshold * sw) {
            continue; // the base lost load that the walls did not take: no avalanche
        }
        let recurrence = events
            .last()
            .map(|e| t[start] - e.t_start)
            .unwrap_or(f64::NAN);
        events.push(Event {
            start,
            end,
            t_start: t[start],
            t_end: t[end],
            d_base: base[end] - base[start],
            d_wall: wall[end] - wall[start],
            impulse,
            recurrence,
            base_z: base_z.map(|z| z[start]).unwrap_or(f64::NAN),
        });
    }
    events
}

/// Statistics of a set of event sizes s = |ΔF_base| [dyn]: count, and maximum-likelihood fits of
/// an exponential and a power law above the smallest size, with their log-likelihoods.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SizeStats {
    /// Events.
    pub count: usize,
    /// Mean size [dyn].
    pub mean: f64,
    /// Smallest size (the fits' lower cut) [dyn].
    pub s_min: f64,
    /// Exponential p(s) ∝ e^{−(s − s_min)/s0}: s0 [dyn].
    pub exp_scale: f64,
    /// Its log-likelihood.
    pub exp_loglik: f64,
    /// Power law p(s) ∝ s^{−τ} above s_min: τ.
    pub power_tau: f64,
    /// Its log-likelihood.
    pub power_loglik: f64,
}

/// Fits both laws to the sizes (NaN fields when fewer than 2 events).
pub fn size_stats(sizes: &[f64]) -> SizeStats {
    let s: Vec<f64> = sizes
        .iter()
        .copied()
        .filter(|x| x.is_finite() && *x > 0.0)
        .collect();
    let n = s.len();
    let nan = f64::NAN;
    if n < 2 {
        return SizeStats {
            count: n,
            mean: s.first().copied().unwrap_or(nan),
            s_min: nan,
            exp_scale: nan,
            exp_loglik: nan,
            power_tau: nan,
            power_loglik: nan,
        };
    }
    let s_min = s.iter().copied().fold(f64::INFINITY, f64::min);
    let mean = s.iter().sum::<f64>() / n as f64;
    let s0 = (mean - s_min).max(1e-300);
    let exp_loglik = -(n as f64) * s0.ln() - s.iter().map(|x| (x - s_min) / s0).sum::<f64>();
    let logs: f64 = s.iter().map(|x| (x / s_min).ln()).sum();
    let tau = 1.0 + n as f64 / logs.max(1e-300);
    let power_loglik = n as f64 * ((tau - 1.0) / s_min).ln() - tau * logs;
    SizeStats {
        count: n,
        mean,
        s_min,
        exp_scale: s0,
        exp_loglik,
        power_tau: tau,
        power_loglik,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn gauss(rng: &mut ChaCha8Rng) -> f64 {
        use rand::RngExt;
        // Box–Muller.
        let (u, v): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random_range(0.0..1.0));
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// 20 planted drops of 30 σ (the base loses what the walls gain, over 3 samples) in 40 000
    /// samples of unit Gaussian noise: all 20 found, at their places, and nothing else; the
    /// same noise with no drops gives no event at the default threshold (P(z < −6) ≈ 1e−9).
    #[test]
    fn planted_events_are_found_and_noise_gives_none() {
        let n = 40_000;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let noise_b: Vec<f64> = (0..n).map(|_| gauss(&mut rng)).collect();
        let noise_w: Vec<f64> = (0..n).map(|_| gauss(&mut rng)).collect();
        let at: Vec<usize> = (0..20).map(|k| 1000 + k * 1900).collect();
        let mut base = vec![1000.0; n];
        let mut wall = vec![500.0; n];
        for i in 0..n {
            let lost: f64 = at
                .iter()
                .map(|&a| {
                    if i >= a + 3 {
                        30.0
                    } else if i >= a {
                        10.0 * (i - a + 1) as f64
                    } else {
                        0.0
                    }
                })
                .sum();
            base[i] += noise_b[i] - lost;
            wall[i] += noise_w[i] + lost;
        }
        let ev = detect(&t, &base, &wall, None, &Detector::default());
        assert_eq!(ev.len(), at.len(), "{ev:?}");
        for (e, &a) in ev.iter().zip(&at) {
            assert!(e.start <= a && e.end >= a && e.end <= a + 8, "{e:?} vs {a}");
            assert!(
                (e.d_base + 30.0).abs() < 8.0 && (e.d_wall - 30.0).abs() < 8.0,
                "{e:?}"
            );
        }
        assert!((ev[1].recurrence - 1.9).abs() < 0.01);
        let quiet_b: Vec<f64> = noise_b.iter().map(|x| 1000.0 + x).collect();
        let quiet_w: Vec<f64> = noise_w.iter().map(|x| 500.0 + x).collect();
        assert!(detect(&t, &quiet_b, &quiet_w, None, &Detector::default()).is_empty());
        // A steady decline of the base (the walls taking load steadily) is no avalanche.
        let ramp_b: Vec<f64> = quiet_b
            .iter()
            .enumerate()
            .map(|(i, x)| x - 0.05 * i as f64)
            .collect();
        let ramp_w: Vec<f64> = quiet_w
            .iter()
            .enumerate()
            .map(|(i, x)| x + 0.05 * i as f64)
            .collect();
        assert!(detect(&t, &ramp_b, &ramp_w, None, &Detector::default()).is_empty());
        // A drop of the base alone (the walls do not take the load) is no avalanche.
        let alone = detect(&t, &base, &quiet_w, None, &Detector::default());
        assert!(alone.is_empty(), "{alone:?}");
    }

    /// Exponential sizes are told from a power law by the likelihoods, and the fitted scale is
    /// the mean excess (MLE), within 10 % for 2 000 draws.
    #[test]
    fn size_statistics_tell_exponential_from_power_law() {
        use rand::RngExt;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let exp: Vec<f64> = (0..2000)
            .map(|_| 1.0 - 5.0 * rng.random_range(1e-12..1.0f64).ln())
            .collect();
        let s = size_stats(&exp);
        assert!((s.exp_scale - 5.0).abs() < 0.5, "{s:?}");
        assert!(s.exp_loglik > s.power_loglik, "{s:?}");
        let pow: Vec<f64> = (0..2000)
            .map(|_| rng.random_range(1e-12..1.0f64).powf(-1.0 / 1.5))
            .collect();
        let p = size_stats(&pow);
        assert!((p.power_tau - 2.5).abs() < 0.15, "{p:?}");
        assert!(p.power_loglik > p.exp_loglik, "{p:?}");
        assert!(size_stats(&[1.0]).exp_scale.is_nan());
    }
}

/// The avalanches of one point's lowering stages, read from its `forces.parquet`.
#[derive(Debug, Clone)]
pub struct PointEvents {
    /// The events.
    pub events: Vec<Event>,
    /// Duration of the lowering samples [s].
    pub duration: f64,
    /// Base displacement over them [cm] (≥ 0).
    pub displacement: f64,
}

/// Detects the avalanches of the point in `dir` (its `forces.parquet`, rows of the stages whose
/// kind is `lower` in the manifest's plan, or, without a manifest, rows whose base moves) and
/// writes `avalanches.parquet` beside it. `None` when the point has no wall-force samples.
pub fn for_point(dir: &std::path::Path, det: &Detector) -> crate::Result<Option<PointEvents>> {
    let path = dir.join("forces.parquet");
    if !path.is_file() {
        return Ok(None);
    }
    let t = crate::table::read(&path)?;
    let (time, stage) = (t.f("time", &path)?, t.s("stage", &path)?);
    let (bn, lt, rt, bz) = (
        t.f("base_normal", &path)?,
        t.f("left_tangential", &path)?,
        t.f("right_tangential", &path)?,
        t.f("base_z", &path)?,
    );
    let lower = crate::mobilisation::lower_stages(dir);
    let rows: Vec<usize> = (0..t.rows)
        .filter(|&i| {
            if lower.is_empty() {
                i > 0 && bz[i] != bz[i - 1]
            } else {
                lower.contains(&stage[i])
            }
        })
        .collect();
    if rows.len() < 2 {
        return Ok(None);
    }
    let pick = |v: &[f64]| rows.iter().map(|&i| v[i]).collect::<Vec<f64>>();
    let (tt, b, z) = (pick(time), pick(bn), pick(bz));
    let w: Vec<f64> = rows.iter().map(|&i| lt[i] + rt[i]).collect();
    let events = detect(&tt, &b, &w, Some(&z), det);
    use crate::table::Column;
    let col = |n: &'static str, u: &'static str, f: &dyn Fn(&Event) -> f64| {
        Column::F64(n, u, events.iter().map(f).collect())
    };
    crate::table::write(
        &dir.join("avalanches.parquet"),
        vec![
            col("start", "s", &|e| e.t_start),
            col("end", "s", &|e| e.t_end),
            col("base_z", "cm", &|e| e.base_z),
            col("d_base_normal", "dyn", &|e| e.d_base),
            col("d_wall_tangential", "dyn", &|e| e.d_wall),
            col("impulse", "dyn*s", &|e| e.impulse),
            col("recurrence", "s", &|e| e.recurrence),
        ],
    )?;
    Ok(Some(PointEvents {
        events,
        duration: tt[tt.len() - 1] - tt[0],
        displacement: (z[0] - z[z.len() - 1]).abs(),
    }))
}

/// Logarithmic histogram of positive sizes: `bins` bins from the smallest to the largest.
pub fn log_histogram(sizes: &[f64], bins: usize) -> Vec<(f64, f64, usize)> {
    let s: Vec<f64> = sizes
        .iter()
        .copied()
        .filter(|x| x.is_finite() && *x > 0.0)
        .collect();
    if s.is_empty() || bins == 0 {
        return vec![];
    }
    let lo = s.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = s.iter().copied().fold(0.0f64, f64::max) * (1.0 + 1e-9);
    let (l0, l1) = (lo.ln(), hi.ln().max(lo.ln() + 1e-9));
    let edge = |k: usize| (l0 + (l1 - l0) * k as f64 / bins as f64).exp();
    let mut out: Vec<(f64, f64, usize)> = (0..bins).map(|k| (edge(k), edge(k + 1), 0)).collect();
    for x in s {
        let k = (((x.ln() - l0) / (l1 - l0)) * bins as f64).floor() as usize;
        out[k.min(bins - 1)].2 += 1;
    }
    out
}
