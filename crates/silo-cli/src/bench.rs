//! `silo bench`: the arguments and output around `silo_runner::bench`.

use silo_runner::bench::{BenchRequest, measure, store};
use std::process::ExitCode;

/// Options of `silo bench`.
#[derive(clap::Args)]
pub struct BenchArgs {
    /// cpu or cuda.
    #[arg(long, default_value = "cpu", value_parser = ["cpu", "cuda"])]
    pub backend: String,
    /// Grains in the column.
    #[arg(long, default_value_t = 2000)]
    pub grains: usize,
    /// CPU threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Simulated settling time before timing [s].
    #[arg(long, default_value_t = 0.3)]
    pub settle: f64,
    /// Timed steps.
    #[arg(long, default_value_t = 4000)]
    pub steps: u64,
    /// Measure, print, but do not write the cache.
    #[arg(long)]
    pub no_cache: bool,
}

/// `silo bench`.
pub fn bench_cmd(a: BenchArgs) -> ExitCode {
    let req = BenchRequest {
        cuda: a.backend == "cuda",
        grains: a.grains,
        threads: a.threads,
        settle: a.settle,
        steps: a.steps,
    };
    let m = match measure(&req, &crate::cluster::Stderr) {
        Ok(m) => m,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    if !a.no_cache {
        match store(&m) {
            Ok(p) => errln!(
                "cached in {} (`silo plan` prices runs with it)",
                p.display()
            ),
            Err(e) => {
                errln!("error: {e}");
                return ExitCode::from(1);
            }
        }
    }
    outln!("{}", serde_json::to_string(&m).unwrap_or_default());
    ExitCode::SUCCESS
}
