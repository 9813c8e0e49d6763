//! The roofline picture of docs/performance.md: achieved particle-steps per second of the CUDA
//! backend against the two floors that bound it, the launch latency of a step (two kernels from
//! a graph) and the memory traffic of a grain-step at the card's bandwidth.
//!
//!     cargo run -p silo-analysis --example roofline -- docs/performance/gpu_rates.csv docs/performance/roofline.png
//!     cargo run -p silo-analysis --example roofline -- docs/performance/gpu_rates_h200.csv docs/performance/roofline_h200.png "NVIDIA H200" 4.8 3.88
//!
//! The CSV (lines starting with `#` are comments) has columns grains, us_per_step,
//! particle_steps_per_second, version, system; each version (e.g. the kernels before and after
//! a change) is drawn as its own series, and rows whose version starts with `target` as the
//! targets. Constants of the bound (docs/performance.md, "The byte floor"): 340 B per
//! grain-step, and by default an H100 SXM's 3.35 TB/s and the latency floor of a step replayed
//! from a graph (7.6 µs, two kernels); the optional arguments name another card, its bandwidth
//! [TB/s] and its latency floor [µs].

use silo_analysis::chart::{Format, Series, Style, Xy, draw_xy, render};
use std::path::PathBuf;

/// Bytes a grain-step must move [B].
const BYTES_PER_GRAIN_STEP: f64 = 340.0;
/// Memory bandwidth of the default card [B/s].
const BANDWIDTH: f64 = 3.35e12;
/// Time of a step that moves almost nothing on the default card: two kernels replayed from a
/// graph [s].
const LATENCY: f64 = 7.6e-6;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: roofline RATES.csv OUT.png [CARD BANDWIDTH_TB/s LATENCY_µs]";
    let (csv, png, card, bandwidth, latency) = match args.as_slice() {
        [csv, png] => (csv, png, "H100 80GB HBM3".to_string(), BANDWIDTH, LATENCY),
        [csv, png, card, bw, lat] => {
            let num = |v: &str, what: &str| -> Result<f64, String> {
                v.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite() && *x > 0.0)
                    .ok_or_else(|| format!("{what} `{v}` is not a positive number ({usage})"))
            };
            (
                csv,
                png,
                card.clone(),
                num(bw, "BANDWIDTH_TB/s")? * 1e12,
                num(lat, "LATENCY_µs")? * 1e-6,
            )
        }
        _ => return Err(usage.into()),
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
    let (targets, measured): (Vec<_>, Vec<_>) = measured
        .into_iter()
        .partition(|m| m.2.starts_with("target"));
    let target_name = targets.first().map(|t| t.2.clone()).unwrap_or_default();
    let mut versions: Vec<String> = Vec::new();
    for m in &measured {
        if !versions.contains(&m.2) {
            versions.push(m.2.clone());
        }
    }
    let bound = |n: f64| n / latency.max(BYTES_PER_GRAIN_STEP * n / bandwidth);
    let (lo, hi) = (1e3f64, 4e6f64);
    let curve: Vec<(f64, f64, f64)> = (0..=60)
        .map(|k| lo * (hi / lo).powf(k as f64 / 60.0))
        .map(|n| (n, bound(n), f64::NAN))
        .collect();
    let xy = Xy {
        title: format!("CUDA backend, {card}: achieved vs floors"),
        x_label: "grains stepped together".into(),
        y_label: "particle-steps / s".into(),
        series: [
            Series {
                name: format!(
                    "floor: max({:.2} µs, {} B x N / {:.2} TB/s) per step",
                    latency * 1e6,
                    BYTES_PER_GRAIN_STEP,
                    bandwidth / 1e12
                ),
                pts: curve,
                style: Style::Dashed,
                color: 7,
            },
            Series {
                name: target_name,
                pts: targets.iter().map(|t| (t.0, t.1, f64::NAN)).collect(),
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
