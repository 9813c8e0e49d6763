//! `silo plot`: the paper's figures as PNG (or SVG) from a sweep's tables.

use silo_analysis::chart::Format;
use silo_analysis::plot::{FIGURES, PlotOptions, plot};
use std::path::PathBuf;
use std::process::ExitCode;

/// Options of `silo plot`.
#[derive(clap::Args)]
pub struct PlotArgs {
    /// Results: an experiment's folder (as `silo run` printed it) or one point's.
    pub dir: PathBuf,
    /// Only this figure (the paper's number: 1, 2, 3 (also 4, 11), 5, 6, 7 (also 12), 8, 9, 10);
    /// default: every figure whose tables exist.
    #[arg(long)]
    pub figure: Option<u32>,
    /// Output folder (default: DIR/figures).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write SVG instead of PNG.
    #[arg(long)]
    pub svg: bool,
    /// Image width [px].
    #[arg(long, default_value_t = 1000)]
    pub width: u32,
    /// Image height [px].
    #[arg(long, default_value_t = 700)]
    pub height: u32,
    /// The sweep axis that sets the column height (figs. 3, 5).
    #[arg(long, default_value = "grains.count")]
    pub axis: String,
    /// Another results folder (or summary file) drawn in the same figure (repeatable): figs. 3,
    /// 5, 11 draw its series too; fig. 12 lays each folder's tallest column's wall normal stress
    /// over the others (scaled by L when the widths differ).
    #[arg(long = "with", value_name = "DIR")]
    pub with: Vec<PathBuf>,
}

pub fn plot_cmd(a: PlotArgs) -> ExitCode {
    for d in std::iter::once(&a.dir).chain(&a.with) {
        if !d.exists() {
            errln!("error: no such folder: {}", d.display());
            return ExitCode::from(2);
        }
    }
    if !(100..=10_000).contains(&a.width) || !(100..=10_000).contains(&a.height) {
        errln!("error: --width and --height must be 100…10000 px");
        return ExitCode::from(2);
    }
    let o = PlotOptions {
        out: a.out.clone().unwrap_or_else(|| a.dir.join("figures")),
        format: if a.svg { Format::Svg } else { Format::Png },
        size: (a.width, a.height),
        axis: a.axis.clone(),
        with: a.with.clone(),
    };
    let (files, errs) = plot(&a.dir, a.figure, &o);
    for f in &files {
        outln!("{}", f.display());
    }
    for e in &errs {
        errln!(
            "{}: {e}",
            if a.figure.is_some() {
                "error"
            } else {
                "skipped"
            }
        );
    }
    if files.is_empty() {
        errln!(
            "error: no figure drawn. Figures: {}",
            FIGURES
                .iter()
                .map(|(n, w)| format!("{n}: {w}"))
                .collect::<Vec<_>>()
                .join("; ")
        );
        return ExitCode::from(1);
    }
    if a.figure.is_some() && !errs.is_empty() {
        return ExitCode::from(1);
    }
    ExitCode::SUCCESS
}
