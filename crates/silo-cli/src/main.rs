//! The `silo` command line: `silo check` lints `.silo` files, `silo plan` prints the lowered
//! plan. The only crate that prints.

use clap::{Parser, Subcommand, ValueEnum};
use silo_lang::{Checked, FsLoader, Severity, check_with};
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
/// run goes on to write its tables (the run log keeps the lines, see `run::say!`).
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
mod lock;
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
        } => run_plan(&file, json, point, experiment.as_deref(), &sets),
        Command::Run(args) => run::run_file(args),
        Command::Fit(args) => fit::fit_cmd(args),
        Command::Plot(args) => plot::plot_cmd(args),
        Command::Submit(args) => cluster::submit_cmd(args),
        Command::Bench(args) => bench::bench_cmd(args),
        Command::Status(args) => cluster::status_cmd(args),
        Command::Collect(args) => cluster::collect_cmd(args),
    }
}

/// The .silo files of `paths` (files as given, folders recursively, sorted); a folder reached
/// twice (a symlink loop, or a link to a folder already listed) is read once.
fn collect(paths: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    collect_from(paths, &mut std::collections::HashSet::new())
}

fn collect_from(
    paths: &[PathBuf],
    seen: &mut std::collections::HashSet<PathBuf>,
) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let real = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
            if !seen.insert(real) {
                continue;
            }
            let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| format!("cannot read folder {}: {e}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            entries.sort();
            let files: Vec<PathBuf> = entries
                .iter()
                .filter(|e| {
                    e.is_file() && e.extension().is_some_and(|x| x == "silo" || x == "rhai")
                })
                .cloned()
                .collect();
            out.extend(files);
            let dirs: Vec<PathBuf> = entries.into_iter().filter(|e| e.is_dir()).collect();
            out.extend(collect_from(&dirs, seen)?);
        } else if p.exists() {
            out.push(p.clone());
        } else {
            return Err(format!("no such file or folder: {}", p.display()));
        }
    }
    Ok(out)
}

fn run_check(paths: &[PathBuf], format: Format, deny_warnings: bool, sets: &[String]) -> ExitCode {
    let files = match collect(paths) {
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

/// Steps of one stage of a plan: a settle stage counted at its time limit (an upper bound), a
/// lower or custom stage at its duration, a fill stage as 0.
fn stage_steps(p: &silo_plan::Plan, s: &silo_plan::Stage) -> u64 {
    silo_plan::priced_steps(s, p.integrator.dt)
}

/// Upper bounds of the steps (all points) and particle-steps of `plans` ([`stage_steps`]).
fn cost(plans: &[silo_plan::Plan]) -> (u64, f64) {
    let (mut steps, mut psteps) = (0u64, 0.0f64);
    for p in plans {
        let n: u64 = p.stages.iter().map(|s| stage_steps(p, s)).sum();
        steps = steps.saturating_add(n);
        psteps += n as f64 * p.grains.count as f64;
    }
    (steps, psteps)
}

/// Per stage (by name, in order): kind, steps over all points, particle-steps, and whether
/// that is an upper bound (a settle stage ends on its condition).
fn stage_costs(plans: &[silo_plan::Plan]) -> Vec<(String, &'static str, u64, f64, bool)> {
    use silo_plan::StageKind;
    let mut out: Vec<(String, &'static str, u64, f64, bool)> = Vec::new();
    for p in plans {
        for s in &p.stages {
            let (kind, upper) = match &s.kind {
                StageKind::Fill(_) => ("fill", false),
                StageKind::Settle(_) => ("settle", true),
                StageKind::Lower(_) => ("lower", false),
                StageKind::Custom(_) => ("custom", false),
            };
            let n = stage_steps(p, s);
            let ps = n as f64 * p.grains.count as f64;
            match out.iter_mut().find(|r| r.0 == s.name) {
                Some(r) => {
                    r.2 = r.2.saturating_add(n);
                    r.3 += ps;
                }
                None => out.push((s.name.clone(), kind, n, ps, upper)),
            }
        }
    }
    out
}

fn run_plan(
    file: &Path,
    json: bool,
    point: Option<usize>,
    experiment: Option<&str>,
    sets: &[String],
) -> ExitCode {
    let out: Checked = check_with(&file.to_string_lossy(), &FsLoader, sets);
    if out.has_errors() {
        for d in &out.diagnostics {
            errln!("{}", out.sources.render_human(d));
        }
        errln!(
            "error: {} has errors; run `silo check` for details",
            file.display()
        );
        return ExitCode::from(1);
    }
    let mut exps = Vec::new();
    let mut human = String::new();
    for e in &out.experiments {
        if experiment.is_some_and(|x| x != e.name) {
            continue;
        }
        let plans: Vec<_> = match point {
            Some(k) => match e.plans.get(k) {
                Some(p) => vec![p.clone()],
                None => {
                    errln!(
                        "error: experiment `{}` has {} sweep points; --point {k} is out of range",
                        e.name,
                        e.plans.len()
                    );
                    return ExitCode::from(2);
                }
            },
            None => e.plans.clone(),
        };
        let (steps, psteps) = cost(&plans);
        let stages = stage_costs(&plans);
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let ((cpu_s, cpu_src), (gpu_s, gpu_src)) = bench::estimate(&plans, cores);
        let mut text = format!(
            "{}: {} point{}, {:.3e} particle-steps and {:.3e} steps at most (settle stages at their time limit)\n",
            e.name,
            plans.len(),
            if plans.len() == 1 { "" } else { "s" },
            psteps,
            steps as f64,
        );
        text += &format!(
            "  {:<14} {:<7} {:>16} {:>16}\n",
            "stage", "kind", "steps", "particle-steps"
        );
        for (name, kind, n, ps, upper) in &stages {
            let show = |x: f64| match (x == 0.0, *upper) {
                (true, _) => "0".to_string(),
                (false, true) => format!("≤ {x:.3e}"),
                (false, false) => format!("{x:.3e}"),
            };
            text += &format!(
                "  {:<14} {:<7} {:>16} {:>16}\n",
                name,
                kind,
                show(*n as f64),
                show(*ps)
            );
        }
        text += &format!(
            "  estimated wall time: ≈ {} on this CPU ({cores} thread{}; rate: {cpu_src}), ≈ {} on one GPU ({gpu_src}); settle stages may end sooner\n",
            bench::human(cpu_s),
            if cores == 1 { "" } else { "s" },
            bench::human(gpu_s),
        );
        human.push_str(&text);
        exps.push(serde_json::json!({
            "experiment": e.name,
            "points": e.plans.len(),
            "cost": {
                "steps_max": steps,
                "particle_steps_max": psteps,
                "stages": stages.iter().map(|(name, kind, n, ps, upper)| serde_json::json!({
                    "stage": name, "kind": kind, "steps": n, "particle_steps": ps, "upper_bound": upper,
                })).collect::<Vec<_>>(),
                "estimated_seconds": {
                    "cpu": cpu_s, "cpu_threads": cores, "cpu_rate_from": cpu_src,
                    "gpu": gpu_s, "gpu_rate_from": gpu_src,
                },
            },
            "plans": plans,
        }));
    }
    if exps.is_empty() {
        errln!(
            "error: no experiment{} in {}",
            experiment
                .map(|x| format!(" named `{x}`"))
                .unwrap_or_default(),
            file.display()
        );
        return ExitCode::from(2);
    }
    // At a terminal without --json: the price only. Otherwise the price on stderr and the
    // plans as JSON on stdout (for scripts and pipes).
    use std::io::IsTerminal;
    if !json && std::io::stdout().is_terminal() {
        out!("{human}");
        outln!("(the plans themselves: `silo plan FILE --json`)");
        return ExitCode::SUCCESS;
    }
    err!("{human}");
    outln!(
        "{}",
        serde_json::to_string_pretty(
            &serde_json::json!({"units": "CGS (cm, g, s; dyn, erg)", "experiments": exps})
        )
        .unwrap_or_default()
    );
    ExitCode::SUCCESS
}
