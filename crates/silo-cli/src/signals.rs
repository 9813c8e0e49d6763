//! Stopping a run cleanly on a signal: SIGINT (Ctrl-C), SIGTERM (what Slurm, systemd and
//! `timeout` send) and SIGHUP (a closed terminal) all set one flag that the run driver reads
//! between batches; the run finishes its batch, writes every table, the summary and a manifest
//! with status `interrupted`, and exits with 128 + the signal's number (130, 143, 129) — and
//! can be resumed. A second signal of any of these kinds exits at once with that code.

use signal_hook::consts::{SIGHUP, SIGINT, SIGTERM};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

/// The signal that asked the run to stop (0: none), set by the handlers.
static WHICH: std::sync::OnceLock<Arc<AtomicUsize>> = std::sync::OnceLock::new();
/// Whether the "stopping" line was printed.
static ANNOUNCED: AtomicBool = AtomicBool::new(false);

/// Installs the handlers; returns the flag they set.
pub fn install() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let which = Arc::new(AtomicUsize::new(0));
    for sig in [SIGINT, SIGTERM, SIGHUP] {
        // Order matters: the shutdown checks the flag before this signal sets it, so only a
        // second signal exits at once.
        signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, stop.clone())?;
        signal_hook::flag::register(sig, stop.clone())?;
        signal_hook::flag::register_usize(sig, which.clone(), sig as usize)?;
    }
    WHICH.get_or_init(|| which);
    Ok(stop)
}

fn signal() -> usize {
    WHICH.get().map(|w| w.load(Ordering::Relaxed)).unwrap_or(0)
}

fn name(sig: usize) -> &'static str {
    match sig as i32 {
        SIGINT => "SIGINT",
        SIGTERM => "SIGTERM",
        SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}

/// Prints, once per process, that the run is stopping and why (outside the signal handler,
/// where printing is not allowed).
pub fn announce() {
    if !ANNOUNCED.swap(true, Ordering::Relaxed) {
        errln!(
            "\ninterrupted ({}): stopping after the current batch and writing what was measured \
             (signal again to abort)",
            name(signal())
        );
    }
}

/// The exit code of a run stopped by a signal: 128 + its number; `None` if none came.
pub fn exit_code() -> Option<u8> {
    match signal() {
        0 => None,
        s => Some((128 + s) as u8),
    }
}
