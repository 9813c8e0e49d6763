//! What a run tells the person running it: the [`Reporter`] a front end implements (the
//! command line draws bars with indicatif), and the run log the runner keeps itself.

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};

/// Receives what a run has to say. Every method but [`Reporter::say`] has a default that shows
/// nothing, so a quiet caller implements one method. Called from the threads of an ensemble
/// too, hence `Sync`; progress comes from one point at a time (an ensemble's first member
/// stands for all).
pub trait Reporter: Sync {
    /// A line for the person running: notes, warnings, each point's announcement and summary.
    /// It is in the run log already when one is open.
    fn say(&self, line: &str);
    /// Where an experiment's results are, once something was written there.
    fn results(&self, _root: &Path) {}
    /// A sweep of `points` points, `particle_steps` in all (settle stages at their limit),
    /// starts.
    fn sweep_started(&self, _points: usize, _particle_steps: u64) {}
    /// A point of the sweep ended: `done` of `points`, worth `particle_steps`.
    fn point_done(&self, _particle_steps: u64, _done: usize, _points: usize) {}
    /// The sweep of one experiment ended.
    fn sweep_ended(&self) {}
    /// A stage of the point now running starts: `total` steps at most; `open_ended` when it
    /// ends on its condition (a settle stage), maybe sooner.
    fn stage_started(&self, _stage: &str, _total: u64, _open_ended: bool) {}
    /// Progress of that stage: `done` steps, simulated `time` [s], `rate` [particle-steps/s].
    fn stage_progress(&self, _done: u64, _time: f64, _rate: f64) {}
    /// The point stopped stepping (its progress display can go).
    fn point_stepped(&self) {}
    /// A progress line, about every 10 s of a stage (in the run log already): for a display
    /// without bars.
    fn progress_line(&self, _line: &str) {}
    /// Whether the run should stop now (a signal): the points write what they measured,
    /// checkpoint, and end `interrupted`.
    fn interrupted(&self) -> bool {
        false
    }
}

/// A reporter that shows nothing (for scripts and tests that read the results folder).
pub struct Quiet;

impl Reporter for Quiet {
    fn say(&self, _line: &str) {}
}

/// A reporter that collects every line said (for tests).
#[derive(Default)]
pub struct Collect {
    /// The lines said, in order.
    pub lines: Mutex<Vec<String>>,
}

impl Collect {
    /// Every line said so far, joined by newlines.
    pub fn text(&self) -> String {
        self.lines.lock().map(|l| l.join("\n")).unwrap_or_default()
    }
}

impl Reporter for Collect {
    fn say(&self, line: &str) {
        if let Ok(mut l) = self.lines.lock() {
            l.push(line.to_string());
        }
    }
    fn results(&self, root: &Path) {
        self.say(&format!("results: {}", root.display()));
    }
}

/// The run's context: the reporter and the experiment's `run.log` — what the terminal shows,
/// without the bars (progress lines, notes, stage starts, timings and each point's summary), as
/// `log.lammps` is for LAMMPS; appended to, one header line per invocation.
pub(crate) struct Ctx<'r> {
    pub reporter: &'r dyn Reporter,
    log: Mutex<Option<std::fs::File>>,
    /// Whether the "running on the CPU" note was given (once per run, not per point).
    pub cpu_noted: AtomicBool,
}

impl<'r> Ctx<'r> {
    pub fn new(reporter: &'r dyn Reporter) -> Ctx<'r> {
        Ctx {
            reporter,
            log: Mutex::new(None),
            cpu_noted: AtomicBool::new(false),
        }
    }

    /// Says `line` and logs it.
    pub fn say(&self, line: &str) {
        self.reporter.say(line);
        self.log(line);
    }

    /// Appends `line` to the open run log (if any); a log that cannot be written is dropped
    /// with one warning, never failing the run.
    pub fn log(&self, line: &str) {
        use std::io::Write;
        if let Ok(mut g) = self.log.lock()
            && let Some(f) = g.as_mut()
            && let Err(e) = writeln!(f, "{line}")
        {
            *g = None;
            drop(g);
            self.reporter.say(&format!(
                "warning: run.log can no longer be written ({e}); the run goes on"
            ));
        }
    }

    /// Opens `path` as the run log (appending), with a header naming this invocation.
    pub fn open_log(&self, path: &Path) {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path);
        match file {
            Ok(f) => {
                if let Ok(mut g) = self.log.lock() {
                    *g = Some(f);
                }
                let args: Vec<String> = std::env::args().collect();
                self.log(&format!(
                    "== silo {} at unix time {:.0}, pid {}: {}",
                    env!("CARGO_PKG_VERSION"),
                    crate::now(),
                    std::process::id(),
                    args.join(" ")
                ));
            }
            Err(e) => self.reporter.say(&format!(
                "warning: cannot open {} ({e}); no run log",
                path.display()
            )),
        }
    }

    pub fn close_log(&self) {
        if let Ok(mut g) = self.log.lock() {
            *g = None;
        }
    }

    /// True the first time only.
    pub fn first_cpu_note(&self) -> bool {
        !self.cpu_noted.swap(true, Ordering::Relaxed)
    }
}
