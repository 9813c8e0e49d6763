//! The ABI between the Rust host code and the kernels: the per-silo constants as the kernels
//! lay them out, the capacities both sides size arrays with, and the `-D` options that hand
//! those values to NVRTC (so `dem.cu` never holds a number of its own; it refuses to compile
//! without them). The kernels loader (`kernels.rs`) and the ensemble (`ensemble/`) both use it.

use cudarc::driver::DeviceRepr;

/// Cell capacity (`CELL_CAP` in dem.cu, passed to NVRTC by [`nvrtc_defines`]).
pub(crate) const CELL_CAP: usize = 8;
/// Branch cuts one contact may have in obs_stress (`MAX_CUTS` in measure.cu, passed to NVRTC by
/// [`nvrtc_defines`]).
pub(crate) const MAX_CUTS: usize = 64;

/// Per-silo constants, laid out as `struct Silo` in dem.cu.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SiloParams {
    pub(crate) width: f64,
    pub(crate) base_z0: f64,
    pub(crate) base_v: f64,
    pub(crate) gravity: f64,
    pub(crate) k_n: f64,
    pub(crate) k_s: f64,
    pub(crate) gamma_n: f64,
    pub(crate) gamma_s: f64,
    pub(crate) mu: f64,
    pub(crate) mu_w: f64,
    pub(crate) cell_w: f64,
    pub(crate) cell_h: f64,
    pub(crate) z_lo: f64,
    pub(crate) skin: f64,
    pub(crate) half_skin2: f64,
    pub(crate) base_step0: i64,
    pub(crate) nx: i32,
    pub(crate) nz: i32,
    pub(crate) cell0: i32,
    pub(crate) grain0: i32,
    pub(crate) count: i32,
    /// 1 while the silo is stepped; 0 once it left its ensemble.
    pub(crate) active: i32,
    /// The Coulomb-cap rule, `silo_plan::CapRule::code()`.
    pub(crate) cap: i32,
    /// The silo's index in its ensemble: its error records are the kernels' `errors` words
    /// `ERR_KINDS * index ..` (and the field pads the struct to its 8-byte alignment).
    pub(crate) index: i32,
}

// SAFETY: SiloParams is #[repr(C)], Copy, made of plain numbers, and matches `struct Silo` in
// dem.cu field for field (f64 ×15, i64, i32 ×8: 160 bytes, 8-byte aligned; asserted here and,
// against the size passed as -DSILO_PARAMS_SIZE, by a static_assert in dem.cu).
unsafe impl DeviceRepr for SiloParams {}
const _: () = assert!(size_of::<SiloParams>() == 160 && align_of::<SiloParams>() == 8);

/// How `dem_step` gathers its partners (SILO_CUDA_GATHER).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Gather {
    /// Plain pointers, six scalar loads a predictor row, one list slot at a time.
    #[default]
    Scalar,
    /// Pointers `__restrict__` (loads may move ahead of stores and go through the read-only
    /// cache) and a row as three 16-byte loads.
    Vector,
    /// Vector, and the next slot's row and ζ loaded before the current slot is evaluated
    /// (latency hidden at the price of registers).
    Ahead,
}

/// How the step kernels are built (a compilation of the module each; the arithmetic is the same
/// in every one, only registers and the order and width of loads differ).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Variant {
    /// Register cap of `dem_step` and `dem_build` (0: the compiler's choice).
    pub maxreg: u32,
    /// How `dem_step` gathers.
    pub gather: Gather,
    /// Whether the per-step kernels wait for the previous kernel of the stream themselves
    /// (`griddepcontrol`, for programmatic dependent launch: SILO_CUDA_PDL).
    pub pdl: bool,
    /// Whether the one-kernel-a-step kernels with several threads a grain issue every load that
    /// no other load decides at their top (SILO_CUDA_HOIST): fewer round trips to memory a step.
    pub hoist: bool,
    /// Whether `dem_step` asks at its top, without waiting, for the lines of its first list
    /// slots' ids and ζ (into L1) and of its own state (into L2) that it reads later
    /// (SILO_CUDA_PREFETCH).
    pub prefetch: bool,
}

/// The `-D` options of every kernel compilation: the constants both sides rely on, from their
/// Rust definitions, and the step kernels' variant.
pub(crate) fn nvrtc_defines(v: Variant) -> Vec<String> {
    vec![
        format!("-DSLOTS={}", silo_dem::neighbor::SLOTS),
        format!("-DCELL_CAP={CELL_CAP}"),
        format!("-DMAX_CUTS={MAX_CUTS}"),
        format!("-DSILO_PARAMS_SIZE={}", std::mem::size_of::<SiloParams>()),
        format!("-DSTEP_MAXNREG={}", v.maxreg),
        format!("-DSTEP_VECTOR={}", (v.gather != Gather::Scalar) as u32),
        format!("-DGATHER_AHEAD={}", (v.gather == Gather::Ahead) as u32),
        format!("-DSTEP_PDL={}", v.pdl as u32),
        format!("-DSTEP_HOIST={}", v.hoist as u32),
        format!("-DSTEP_PREFETCH={}", v.prefetch as u32),
    ]
}
