//! The roofline picture of docs/performance.md: achieved particle-steps per second of the CUDA
//! backend against the two floors that bound it, the launch latency of a step (two kernels from
//! a graph) and the memory traffic of a grain-step at the card's bandwidth.
//!
//!     cargo run -p silo-analysis --example roofline -- docs/performance/gpu_rates.csv docs/performance/roofline.png
//!
//! The CSV (lines starting with `#` are comments) has columns grains, us_per_step,
//! particle_steps_per_second, system. Constants of the bound (docs/performance.md, "The byte
//! floor"): 340 B per grain-step, 3.35 TB/s (H100 SXM HBM3), 7.6 µs per step at the latency floor.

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
        let f: Vec<&str> = line.splitn(4, ',').collect();
        let num = |i: usize| -> Result<f64, String> {
            f.get(i)
                .and_then(|v| v.trim().parse().ok())
                .ok_or_else(|| format!("{csv}:{}: column {} is not a number", k + 1, i + 1))
        };
        measured.push((num(0)?, num(2)?));
    }
    if measured.is_empty() {
        return Err(format!("{csv}: no rows").into());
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
        series: vec![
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
                name: "measured".into(),
                pts: measured.iter().map(|&(n, r)| (n, r, f64::NAN)).collect(),
                style: Style::Points,
                color: 0,
            },
            Series {
                name: "targets (issue 15): 1e9 at 4 000, 6.5e9 at 1 024 000".into(),
                pts: vec![(4000.0, 1e9, f64::NAN), (1_024_000.0, 6.5e9, f64::NAN)],
                style: Style::Points,
                color: 1,
            },
        ],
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
    for &(n, r) in &measured {
        println!(
            "{n:>9} grains: {r:.3e} particle-steps/s = {:.0} GB/s ({:.0} % of the floor's {:.3e})",
            r * BYTES_PER_GRAIN_STEP / 1e9,
            100.0 * r / bound(n),
            bound(n)
        );
    }
    println!("written: {}", path.display());
    Ok(())
}
