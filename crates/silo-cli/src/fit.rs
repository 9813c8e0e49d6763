//! `silo fit`: the arguments and the Table I printout around `silo_analysis::table1`.

use silo_analysis::avalanche::Detector;
use silo_analysis::fit::RhoB;
use silo_analysis::table1::{Table1, Table1Error, Table1Request, table1};
use std::path::PathBuf;
use std::process::ExitCode;

/// Options of `silo fit`.
#[derive(clap::Args)]
pub struct FitArgs {
    /// Results: an experiment's folder (as `silo run` printed it), a folder of experiments, or
    /// `summary.parquet` files; several are merged.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Where fit.json, fit.parquet and fit_points.parquet go (default: the results folder when
    /// the first path is one; the current folder when it is a file, which is only read).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Output: a table like the paper's Table I, or JSON on stdout.
    #[arg(long, default_value = "human", value_parser = ["human", "json"])]
    pub format: String,
    /// Bulk density in the law: the series' mean (the paper's) or each height's own.
    #[arg(long, default_value = "mean", value_parser = ["mean", "per-point"])]
    pub rho_b: String,
    /// The sweep axis that sets the column height.
    #[arg(long, default_value = "grains.count")]
    pub axis: String,
    /// Bootstrap replicates over seeds (0: none).
    #[arg(long, default_value_t = 1000)]
    pub bootstrap: usize,
    /// Avalanche detector: window of the change [samples].
    #[arg(long, default_value_t = Detector::default().window)]
    pub window: usize,
    /// Avalanche detector: base-force drop [robust σ of its windowed change].
    #[arg(long, default_value_t = Detector::default().threshold)]
    pub threshold: f64,
    /// Avalanche detector: simultaneous wall tangential rise [robust σ].
    #[arg(long, default_value_t = Detector::default().wall_threshold)]
    pub wall_threshold: f64,
    /// Skip avalanche detection.
    #[arg(long)]
    pub no_avalanches: bool,
}

impl FitArgs {
    /// `silo fit PATHS` with every option at its default.
    pub fn defaults(paths: Vec<PathBuf>) -> FitArgs {
        let d = Detector::default();
        FitArgs {
            paths,
            out: None,
            format: "human".into(),
            rho_b: "mean".into(),
            axis: "grains.count".into(),
            bootstrap: 1000,
            window: d.window,
            threshold: d.threshold,
            wall_threshold: d.wall_threshold,
            no_avalanches: false,
        }
    }

    fn request(&self) -> Table1Request {
        Table1Request {
            paths: self.paths.clone(),
            out: self.out.clone(),
            rho_b: if self.rho_b == "mean" {
                RhoB::Mean
            } else {
                RhoB::PerPoint
            },
            axis: self.axis.clone(),
            bootstrap: self.bootstrap,
            detector: Detector {
                window: self.window,
                threshold: self.threshold,
                wall_threshold: self.wall_threshold,
            },
            avalanches: !self.no_avalanches,
        }
    }
}

/// `silo fit`.
pub fn fit_cmd(a: FitArgs) -> ExitCode {
    let t = match table1(&a.request(), &|l| errln!("{l}")) {
        Ok(t) => t,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(match e {
                Table1Error::Load(_) => 2,
                Table1Error::NothingCompleted(_) | Table1Error::Write(_) => 1,
            });
        }
    };
    print(&a, &t);
    if !t.fitted() || !t.errors.is_empty() {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

fn print(a: &FitArgs, t: &Table1) {
    if a.format == "json" {
        let j = serde_json::json!({"series": t.fits, "width_sweeps": t.widths, "avalanches": t.avalanches, "mobilisation": t.mobilisation, "notes": t.notes});
        outln!("{}", serde_json::to_string_pretty(&j).unwrap_or_default());
    } else if t.fitted() || !t.mobilisation.is_empty() {
        out!("{}", t.human(a.bootstrap));
    }
}
