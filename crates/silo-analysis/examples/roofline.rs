//! The roofline picture of docs/performance.md: achieved particle-steps per second of the CUDA
//! backend against the two floors that bound it, the launch latency of a step (two kernels from
//! a graph) and the memory traffic of a grain-step at the card's bandwidth.
//!
//!     cargo run -p silo-analysis --example roofline -- docs/performance/gpu_rates.csv docs/performance/roofline.png
//!
//! The CSV (lines starting with `#` are comments) has columns grains, us_per_step,
//! particle_steps_per_second, version, system; each version (e.g. the kernels before and after
//! a change) is drawn as its own series. Constants of the bound (docs/performance.md, "The byte
//! floor"): 340 B per grain-step, 3.35 TB/s (H100 SXM HBM3), and the latency floor of a step
//! replayed from a graph (7.6 µs, two kernels).

use silo_analysis::chart::{Format, Series, Style, Xy, draw_xy, render};
use std::path::PathBuf;

/// Bytes a grain-step must move [B].
const BYTES_PER_GRAIN_STEP: f64 = 340.0;
/// Memory bandwidth of the card [B/s].
const BANDWIDTH: f64 = 3.35e12;
/// Time of a step that moves almost nothing: two kernels replayed from a graph [s].
const LATENCY: f64 = 7.6e-6;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [csv, png] = args.as_slice() else {
        return Err("usage: roofline RATES.csv OUT.png".into());
    };
    let text = std::fs::read_to_string(csv).map_err(|e| format!("{csv}: {e}"))?;
    let mut measured = Vec::new();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') || line.starts_with("grains,") {
            continue;
        }
        let f: Vec<&str> = line.splitn(5, ',').collect();
        let num = |i: usize| -> Result<f64, String> {
            f.get(i)
                .and_then(|v| v.trim().parse().ok())
                .ok_or_else(|| format!("{csv}:{}: column {} is not a number", k + 1, i + 1))
        };
        let version = f
            .get(3)
            .map(|v| v.trim().to_string())
            .filter(|v| !v.is_empty())
            .ok_or_else(|| format!("{csv}:{}: no version column", k + 1))?;
        measured.push((num(0)?, num(2)?, version));
    }
    if measured.is_empty() {
        return Err(format!("{csv}: no rows").into());
    }
    let mut versions: Vec<String> = Vec::new();
    for m in &measured {
        if !versions.contains(&m.2) {
            versions.push(m.2.clone());
        }
    }
    let bound = |n: f64| n / LATENCY.max(BYTES_PER_GRAIN_STEP * n / BANDWIDTH);
    let (lo, hi) = (1e3f64, 4e6f64);
    let curve: Vec<(f64, f64, f64)> = (0..=60)
        .map(|k| lo * (hi / lo).powf(k as f64 / 60.0))
        .map(|n| (n, bound(n), f64::NAN))
        .collect();
    let xy = Xy {
        title: "CUDA backend, H100 80GB HBM3: achieved vs floors".into(),
        x_label: "grains stepped together".into(),
        y_label: "particle-steps / s".into(),
        series: [
            Series {
                name: format!(
                    "floor: max({} µs, {} B x N / {:.2} TB/s) per step",
                    LATENCY * 1e6,
                    BYTES_PER_GRAIN_STEP,
                    BANDWIDTH / 1e12
                ),
                pts: curve,
                style: Style::Dashed,
                color: 7,
            },
            Series {
                name: "targets (issue 15): 1e9 at 4 000, 6.5e9 at 1 024 000".into(),
                pts: vec![(4000.0, 1e9, f64::NAN), (1_024_000.0, 6.5e9, f64::NAN)],
                style: Style::Points,
                color: 1,
            },
        ]
        .into_iter()
        .chain(versions.iter().enumerate().map(|(k, v)| {
            Series {
                name: format!("measured: {v}"),
                pts: measured
                    .iter()
                    .filter(|m| &m.2 == v)
                    .map(|m| (m.0, m.1, f64::NAN))
                    .collect(),
                style: Style::Points,
                color: if k == 0 { 0 } else { k + 1 },
            }
        }))
        .collect(),
        log_y: true,
        log_x: true,
        x_range: Some((lo, hi)),
    };
    let path = PathBuf::from(png);
    render(
        &path,
        (900, 600),
        Format::Png,
        &|a| draw_xy(a, &xy, 16),
        &|a| draw_xy(a, &xy, 16),
    )?;
    for (n, r, v) in &measured {
        let (n, r) = (*n, *r);
        println!(
            "{v:>8} {n:>9} grains: {r:.3e} particle-steps/s = {:.0} GB/s ({:.0} % of the floor's {:.3e})",
            r * BYTES_PER_GRAIN_STEP / 1e9,
            100.0 * r / bound(n),
            bound(n)
        );
    }
    println!("written: {}", path.display());
    Ok(())
}
