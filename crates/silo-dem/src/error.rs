//! Errors the engine reports instead of panicking.

use thiserror::Error;

/// Everything that can go wrong while building or advancing a simulation.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DemError {
    /// A parameter is outside its physical range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// Parameter name, as in the plan.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What the valid range is.
        reason: String,
    },
    /// The requested grains do not fit the requested lattice or silo.
    #[error("cannot place grains: {0}")]
    Placement(String),
    /// A position, velocity or force became NaN or infinite.
    #[error(
        "non-finite state at step {step}: grain {grain} has {what}; the contact law exploded \
         (usually dt too large for the stiffness, or overlapping initial grains)"
    )]
    NonFinite {
        /// Step at which it was detected.
        step: u64,
        /// Index of the first affected grain.
        grain: usize,
        /// Which quantity.
        what: String,
    },
    /// A grain moved more than half the Verlet skin in a single step: the neighbour list
    /// could miss contacts, so the step is refused.
    #[error(
        "grain {grain} moved more than half the neighbour skin ({skin} cm) in one step at step \
         {step}: the time step is too large for its speed (reduce dt, or raise neighbor.skin_factor)"
    )]
    TooFast {
        /// Step of detection.
        step: u64,
        /// Grain index.
        grain: usize,
        /// The skin [cm].
        skin: f64,
    },
    /// [`DemError::TooFast`] while the base moved at a velocity a hook had set: the advice is
    /// about that hook, not about dt.
    #[error(
        "grain {grain} moved more than half the neighbour skin ({skin} cm) in one step at step \
         {step}, with the base moving at {velocity} cm/s as set by the hook at {origin}{hint}"
    )]
    TooFastHookBase {
        /// Step of detection.
        step: u64,
        /// Grain index.
        grain: usize,
        /// The skin [cm].
        skin: f64,
        /// Base velocity the hook set [cm/s].
        velocity: f64,
        /// The hook's `file:line`.
        origin: String,
        /// What to change.
        hint: String,
    },
    /// A grain escaped or the state exploded while the base moved at a velocity a hook had
    /// set: the hook is the first suspect.
    #[error(
        "{source} — while the base moved at {velocity} cm/s as set by the hook at {origin}: check that hook first"
    )]
    HookBase {
        /// What the engine detected.
        source: Box<DemError>,
        /// Base velocity the hook set [cm/s].
        velocity: f64,
        /// The hook's `file:line`.
        origin: String,
    },
    /// A grain left the region the neighbour grid can cover (e.g. fell through the base).
    #[error("grain {grain} escaped the silo at step {step} (x = {x} cm, z = {z} cm)")]
    Escaped {
        /// Step of detection.
        step: u64,
        /// Grain index.
        grain: usize,
        /// Its position [cm].
        x: f64,
        /// Its position [cm].
        z: f64,
    },
    /// A grain had more neighbours than the fixed slot count.
    #[error(
        "grain {grain} has {count} neighbours within the skin, more than the {max} slots at \
         step {step}: grains overlap far more than a contact law allows (check dt and stiffness)"
    )]
    NeighborOverflow {
        /// Step of detection.
        step: u64,
        /// Grain index.
        grain: usize,
        /// Neighbours found.
        count: usize,
        /// Slots available.
        max: usize,
    },
    /// State handed to a backend does not match its size.
    #[error("state mismatch: {0}")]
    StateMismatch(String),
    /// A backend-specific failure (device errors and the like).
    #[error("{backend} backend: {message}")]
    Backend {
        /// Backend name.
        backend: &'static str,
        /// What went wrong.
        message: String,
    },
}

/// Result alias for the engine.
pub type Result<T, E = DemError> = std::result::Result<T, E>;
