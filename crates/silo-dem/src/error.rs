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
    /// A table, snapshot or manifest could not be encoded or written (`silo-io`): the cause
    /// names the file and the bytes it needed.
    #[error("output: {0}")]
    Output(#[source] Cause),
    /// A rhai hook failed to compile or run (`silo-script`): the cause names the hook's line.
    #[error("{0}")]
    Hook(#[source] Cause),
    /// A checkpoint or failure record could not be encoded or written.
    #[error("checkpoint: {0}")]
    Checkpoint(#[source] Cause),
    /// More grains in one cell of the neighbour grid than it holds (the GPU's fixed cell
    /// capacity): grains overlap far more than a contact law allows.
    #[error(
        "more than {cap} grains in one neighbour cell near grain {grain} at step {step}: grains \
         overlap far more than a contact law allows (check dt and stiffness)"
    )]
    CellOverflow {
        /// Step of detection.
        step: u64,
        /// A grain of the full cell.
        grain: usize,
        /// The cell capacity.
        cap: usize,
    },
    /// The GPU failed (`silo-cuda`'s `CudaError`: no device, a kernel that does not compile,
    /// a driver call that failed).
    #[error("cuda: {0}")]
    Device(#[source] Cause),
    /// A backend-specific failure (device errors and the like).
    #[error("{backend} backend: {message}")]
    Backend {
        /// Backend name.
        backend: &'static str,
        /// What went wrong.
        message: String,
    },
}

impl DemError {
    /// What kind of failure this is, for the exit code and for a reader of the manifest.
    pub fn class(&self) -> FailureClass {
        use FailureClass as C;
        match self {
            DemError::Output(_) | DemError::Checkpoint(_) => C::Output,
            DemError::Hook(_) | DemError::HookBase { .. } | DemError::TooFastHookBase { .. } => {
                C::Hook
            }
            DemError::Backend { .. } | DemError::Device(_) => C::Device,
            DemError::InvalidParameter { .. }
            | DemError::Placement(_)
            | DemError::NonFinite { .. }
            | DemError::TooFast { .. }
            | DemError::Escaped { .. }
            | DemError::NeighborOverflow { .. }
            | DemError::CellOverflow { .. }
            | DemError::StateMismatch(_) => C::Simulation,
        }
    }
}

/// An error from outside the engine (a file, a hook, a checkpoint), kept whole — its type
/// and its chain of causes — while it travels through the engine's [`DemError`].
#[derive(Debug, Clone)]
pub struct Cause(std::sync::Arc<dyn std::error::Error + Send + Sync>);

impl Cause {
    /// Wraps `e`.
    pub fn new(e: impl std::error::Error + Send + Sync + 'static) -> Cause {
        Cause(std::sync::Arc::new(e))
    }
    /// The error inside, to downcast (`cause.get().downcast_ref::<silo_io::OutputError>()`).
    pub fn get(&self) -> &(dyn std::error::Error + Send + Sync + 'static) {
        &*self.0
    }
}

impl std::fmt::Display for Cause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl std::error::Error for Cause {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

impl PartialEq for Cause {
    /// Two causes are equal when they say the same thing.
    fn eq(&self, other: &Cause) -> bool {
        self.to_string() == other.to_string()
    }
}

/// `e` and its causes on one line, each cause left out where the message before it already
/// says it (`output: x.parquet: No space left on device (writing 10 bytes)`).
pub fn report(e: &(dyn std::error::Error + 'static)) -> String {
    let mut out = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        let m = c.to_string();
        if !out.contains(&m) {
            out = format!("{out}: {m}");
        }
        cur = c.source();
    }
    out
}

/// Result alias for the engine.
pub type Result<T, E = DemError> = std::result::Result<T, E>;

/// The kinds of error that end a run, each with its own exit code of `silo run`
/// (docs/outputs.md; the codes themselves are the command line's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FailureClass {
    /// The simulation itself: a non-finite state, an escaped or too fast grain, a neighbour
    /// overflow, an invalid parameter (exit 1).
    Simulation,
    /// A hook failed, or drove the base into one of the above (exit 3).
    Hook,
    /// A table, manifest, snapshot or checkpoint could not be written (exit 4).
    Output,
    /// The backend's device failed (exit 5).
    Device,
}

#[cfg(test)]
mod tests {
    use super::FailureClass;
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: disk full (writing 10 bytes)")]
    struct Outer {
        path: String,
        #[source]
        source: std::io::Error,
    }

    #[test]
    fn classes_and_chains() {
        let io = || std::io::Error::other("disk full");
        let out = DemError::Output(Cause::new(Outer {
            path: "a/forces.parquet".into(),
            source: io(),
        }));
        assert_eq!(out.class(), FailureClass::Output);
        // The cause is kept whole and can be downcast; the one-line report says each thing once.
        match &out {
            DemError::Output(c) => assert!(c.get().downcast_ref::<Outer>().is_some()),
            _ => unreachable!(),
        }
        assert_eq!(
            report(&out),
            "output: a/forces.parquet: disk full (writing 10 bytes)"
        );
        let hook = DemError::Hook(Cause::new(io()));
        let blamed = DemError::HookBase {
            source: Box::new(DemError::Escaped {
                step: 1,
                grain: 0,
                x: 0.0,
                z: -1.0,
            }),
            velocity: 1e5,
            origin: "f.silo:3".into(),
        };
        assert_eq!(blamed.class(), FailureClass::Hook);
        let physics = DemError::NonFinite {
            step: 3,
            grain: 1,
            what: "x".into(),
        };
        let device = DemError::Backend {
            backend: "cuda",
            message: "lost".into(),
        };
        let full = DemError::CellOverflow {
            step: 9,
            grain: 2,
            cap: 8,
        };
        assert_eq!(full.class(), FailureClass::Simulation);
        assert_eq!(hook.class(), FailureClass::Hook);
        assert_eq!(physics.class(), FailureClass::Simulation);
        assert_eq!(device.class(), FailureClass::Device);
        assert_eq!(
            DemError::Device(Cause::new(io())).class(),
            FailureClass::Device
        );
        assert_eq!(
            Cause::new(io()),
            Cause::new(io()),
            "equal when they say the same"
        );
    }
}
