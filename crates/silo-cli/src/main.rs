//! The `silo` command line: arguments, terminal output and exit codes over silo-lang (check,
//! plan), silo-runner (run, submit, status, collect, bench) and silo-analysis (fit, plot). The
//! only crate that prints.

use clap::{Parser, Subcommand, ValueEnum};
use silo_lang::{FsLoader, Severity, check_with};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `println!` that ends the process quietly (exit 0) when standard output is a closed pipe
/// (`silo plan … | head`) instead of panicking; another write error exits 2 with a message.
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let mut o = std::io::stdout().lock();
        if let Err(e) = writeln!(o, $($t)*).and_then(|_| o.flush()) {
            $crate::stdout_failed(e);
        }
    }};
}

/// `print!` with the behaviour of [`outln!`].
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let mut o = std::io::stdout().lock();
        if let Err(e) = write!(o, $($t)*).and_then(|_| o.flush()) {
            $crate::stdout_failed(e);
        }
    }};
}

/// `eprintln!` that never panics: a diagnostic that cannot be written (stderr piped into a
/// reader that went away, `silo run … 2>&1 | tee log` with `tee` killed) is dropped, and the
/// run goes on to write its tables (the runner's run.log keeps the lines).
macro_rules! errln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}

/// `eprint!` with the behaviour of [`errln!`].
macro_rules! err {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr(), $($t)*);
    }};
}

/// Standard output cannot be written: a reader that went away ends us quietly.
fn stdout_failed(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    errln!("error: cannot write to standard output: {e}");
    std::process::exit(2);
}

mod bench;
mod cluster;
mod fit;
mod format;
mod plot;
mod run;
mod signals;

#[derive(Parser)]
#[command(
    name = "silo",
    version,
    about = "Declarative 2D granular-silo experiments (DEM)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Check .silo files and .rhai hook files (or folders, recursively) and report every problem.
    Check {
        /// Files or folders.
        #[arg(required = true)]
        paths: Vec<PathBuf>,
        /// Output format.
        #[arg(long, value_enum, default_value_t = Format::Human)]
        format: Format,
        /// Exit with 1 on warnings too.
        #[arg(long)]
        deny_warnings: bool,
        /// Override a key, `let`, stage setting or sweep axis (repeatable), e.g.
        /// `--set seed=1..=4 --set grains.count=400 --set stage.lower.duration=1.5s`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Rewrite .silo files (or folders, recursively) in the canonical layout; `--check` only
    /// lists the files that are not in it (exit 1).
    Fmt(format::FmtArgs),
    /// A language server for .silo files over stdio (diagnostics as you type, hover, completion,
    /// go to definition, symbols, formatting): point your editor at `silo lsp` (docs/editors.md).
    Lsp,
    /// Run every sweep point of a file (or one) and write Parquet tables.
    Run(run::RunArgs),
    /// Fit Janssen's law to a sweep's results (the paper's Table I), with errors and avalanches.
    Fit(fit::FitArgs),
    /// Draw the paper's figures (PNG or SVG) from a sweep's tables.
    Plot(plot::PlotArgs),
    /// Submit a sweep to a cluster: a Slurm job array of `silo run --points` slices and a
    /// dependent `silo collect` (docs/cluster.md).
    Submit(cluster::SubmitArgs),
    /// Per point of a sweep: completed, running, interrupted, failed (with its error) or not
    /// started, with the scheduler's view of submitted tasks. Exit 1 while any point failed.
    Status(cluster::StatusArgs),
    /// Merge a sweep's completed points into its summary.parquet (and fit Janssen's law when
    /// it is a Table I series). Exit 1 while any point is not complete.
    Collect(cluster::CollectArgs),
    /// Measure this machine's particle-steps per second (cached; `silo plan` prices runs
    /// with it).
    Bench(bench::BenchArgs),
    /// Print the lowered plan of a file: all values in CGS, the sweep expanded.
    Plan {
        /// The .silo file.
        file: PathBuf,
        /// Print the plans as JSON on stdout, with the price, even at a terminal (where
        /// otherwise only the price is shown; piped, the JSON always comes).
        #[arg(long)]
        json: bool,
        /// Only this sweep point (0-based).
        #[arg(long)]
        point: Option<usize>,
        /// Only this experiment (default: all).
        #[arg(long)]
        experiment: Option<String>,
        /// Override a key, `let`, stage setting or sweep axis (repeatable), as in `silo run`.
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// Price the GPU time for this many GPUs, the points spread over them by cost
        /// (longest first to the least-loaded card).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=1024))]
        gpus: u32,
    },
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum Format {
    Human,
    Json,
    Github,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Check {
            paths,
            format,
            deny_warnings,
            sets,
        } => run_check(&paths, format, deny_warnings, &sets),
        Command::Plan {
            file,
            json,
            point,
            experiment,
            sets,
            gpus,
        } => run_plan(
            &file,
            json,
            point,
            experiment.as_deref(),
            &sets,
            gpus as usize,
        ),
        Command::Fmt(args) => format::fmt_cmd(args),
        Command::Lsp => match silo_lsp::run_stdio() {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                errln!("error: silo lsp: {e}");
                ExitCode::from(2)
            }
        },
        Command::Run(args) => run::run_file(args),
        Command::Fit(args) => fit::fit_cmd(args),
        Command::Plot(args) => plot::plot_cmd(args),
        Command::Submit(args) => cluster::submit_cmd(args),
        Command::Bench(args) => bench::bench_cmd(args),
        Command::Status(args) => cluster::status_cmd(args),
        Command::Collect(args) => cluster::collect_cmd(args),
    }
}

fn run_check(paths: &[PathBuf], format: Format, deny_warnings: bool, sets: &[String]) -> ExitCode {
    let files = match silo_lang::loader::source_files(paths) {
        Ok(f) => f,
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let (mut errors, mut warnings) = (0usize, 0usize);
    let mut json = Vec::new();
    for f in &files {
        let out = check_with(&f.to_string_lossy(), &FsLoader, sets);
        for d in &out.diagnostics {
            match d.severity {
                Severity::Error => errors += 1,
                Severity::Warning => warnings += 1,
            }
            match format {
                Format::Human => errln!("{}", out.sources.render_human(d)),
                Format::Github => outln!("{}", out.sources.render_github(d)),
                Format::Json => json.push(out.sources.to_json(d)),
            }
        }
    }
    match format {
        Format::Json => outln!("{}", serde_json::to_string_pretty(&serde_json::json!({"files": files.len(), "errors": errors, "warnings": warnings, "diagnostics": json})).unwrap_or_default()),
        _ => errln!("checked {} file{}: {errors} error{}, {warnings} warning{}", files.len(), if files.len() == 1 { "" } else { "s" }, if errors == 1 { "" } else { "s" }, if warnings == 1 { "" } else { "s" }),
    }
    if errors > 0 || (deny_warnings && warnings > 0) {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}

fn run_plan(
    file: &Path,
    json: bool,
    point: Option<usize>,
    experiment: Option<&str>,
    sets: &[String],
    gpus: usize,
) -> ExitCode {
    let report = match silo_runner::bench::price_file(file, sets, point, experiment, gpus) {
        Ok(r) => r,
        Err(silo_runner::bench::PriceError::Check(diagnostics)) => {
            for d in &diagnostics {
                errln!("{d}");
            }
            errln!(
                "error: {} has errors; run `silo check` for details",
                file.display()
            );
            return ExitCode::from(1);
        }
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    // At a terminal without --json: the price only. Otherwise the price on stderr and the
    // plans as JSON on stdout (for scripts and pipes).
    use std::io::IsTerminal;
    if !json && std::io::stdout().is_terminal() {
        out!("{}", report.human);
        outln!("(the plans themselves: `silo plan FILE --json`)");
    } else {
        err!("{}", report.human);
        outln!(
            "{}",
            serde_json::to_string_pretty(&report.json).unwrap_or_default()
        );
    }
    ExitCode::SUCCESS
}
