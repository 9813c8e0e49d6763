//! The backend seam: upload a state, advance n steps, observe, download. One virtual call per
//! batch of steps, so the seam costs nothing next to the stepping.

use crate::error::Result;
use crate::measure::{Observation, ObserveRequest};
use crate::state::{BaseMotion, Snapshot};

/// A simulation engine for one silo (CPU now; CUDA implements the same trait).
pub trait Backend {
    /// Short backend name ("cpu", "cuda").
    fn name(&self) -> &'static str;
    /// Human-readable device description (CPU model and threads, GPU name).
    fn device(&self) -> String;
    /// Number of grains.
    fn grains(&self) -> usize;
    /// Steps taken so far.
    fn step(&self) -> u64;
    /// Simulated time [s] (step × dt).
    fn time(&self) -> f64;
    /// Current base motion.
    fn base(&self) -> BaseMotion;
    /// Sets the base velocity from the current step on [cm/s]; the base stays where it is.
    /// Fails on a non-finite velocity, or when the device cannot take it.
    fn set_base_velocity(&mut self, velocity: f64) -> Result<()>;
    /// Advances `steps` steps. Stops at the first non-finite value or escaped grain.
    fn advance(&mut self, steps: u64) -> Result<()>;
    /// Measures from the forces of the last step (or of the current state after an upload).
    fn observe(&mut self, req: &ObserveRequest) -> Result<Observation>;
    /// Copies the full state (grains, contact history, base) to the host.
    fn download(&self) -> Result<Snapshot>;
    /// Replaces the full state; the run continues bitwise as from the downloaded one.
    fn upload(&mut self, snapshot: &Snapshot) -> Result<()>;
}
