//! `silo-cuda`: the engine's physics on an NVIDIA GPU, through cudarc.
//!
//! Kernels live in `src/kernels/dem.cu`, embedded in the binary and compiled by NVRTC at start
//! (`--gpu-architecture=compute_90`, falling back to the device's own; `--fmad=false`, so the
//! arithmetic is the CPU backend's operation for operation). libcuda and libnvrtc are loaded
//! at run time: the crate builds and its non-GPU tests run on machines without CUDA.
//!
//! [`CudaEnsemble`] runs many independent silos in one set of arrays and launches;
//! [`CudaBackend`] is an ensemble of one and implements [`silo_dem::Backend`].
//! This is the only crate of the workspace with `unsafe` code; each block says why it is sound.

mod abi;
mod ensemble;
mod kernels;
pub mod parity;

pub use ensemble::{Compaction, CudaBackend, CudaEnsemble, CudaGroup, Stepping};
pub use kernels::{Gather, KERNEL_SOURCE, Variant, compile_ptx, compile_ptx_with, nvrtc_available};

/// What can go wrong on the GPU. Travels through the engine as `DemError::Device`, whole.
#[derive(Debug, thiserror::Error)]
pub enum CudaError {
    /// No driver or no device.
    #[error("no usable GPU: {0}")]
    NoDevice(String),
    /// NVRTC could not compile the kernels (its log is in the message).
    #[error("the kernels do not compile: {0}")]
    Compile(String),
    /// A CUDA driver call failed.
    #[error("a CUDA driver call failed: {0}")]
    Driver(#[from] cudarc::driver::DriverError),
    /// A CUDA graph could not be made.
    #[error("{0}")]
    Graph(&'static str),
    /// A tuning variable of the environment (SILO_CUDA_*) has a value it cannot take.
    #[error("{0}")]
    Setting(String),
}

impl From<CudaError> for silo_dem::DemError {
    fn from(e: CudaError) -> silo_dem::DemError {
        silo_dem::DemError::Device(silo_dem::Cause::new(e))
    }
}

/// Device memory a CUDA ensemble takes per grain [bytes], an upper estimate for sizing
/// ensembles to a card (`silo run` groups no more grains than fit 80 % of a card's free
/// memory): the per-grain arrays ([`ENSEMBLE_ARRAY_BYTES_PER_GRAIN`]), the cell grids
/// ([`ENSEMBLE_GRID_BYTES_PER_GRAIN`]) and one observation's buffers
/// ([`ENSEMBLE_OBSERVE_BYTES_PER_GRAIN`]): 664 + 324 + 124 = 1 112 B with 12 list slots and 8
/// grains a cell. The GPU test `an_ensemble_takes_no_more_memory_than_its_estimate` checks the
/// first two against what an ensemble allocates ([`CudaEnsemble::device_bytes`]).
pub const ENSEMBLE_BYTES_PER_GRAIN: usize = ENSEMBLE_ARRAY_BYTES_PER_GRAIN
    + ENSEMBLE_GRID_BYTES_PER_GRAIN
    + ENSEMBLE_OBSERVE_BYTES_PER_GRAIN;

/// The per-grain arrays of a CUDA ensemble [bytes]: 40 + 3 × SLOTS doubles (two predictors,
/// scratch, velocities, accelerations, θ, masses, inertias and their inverses, reference
/// positions, wall ζ, wall forces; ζ and the two slot forces of each list slot) and 2 + SLOTS
/// 32-bit words (silo, list length, partner ids).
pub const ENSEMBLE_ARRAY_BYTES_PER_GRAIN: usize =
    (40 + 3 * silo_dem::neighbor::SLOTS) * 8 + (2 + silo_dem::neighbor::SLOTS) * 4;

/// The three cell grids (a count and CELL_CAP items a cell, 32-bit) at up to three cells a
/// grain [bytes]: a silo's grid spans its grains' heights at upload plus twelve rows of margin,
/// so a column filled from a lattice above its packed height, or a short one, has more cells
/// than grains (the paper's silos, 100 grains or more in 20 cm, stay under three; very few
/// grains in a wide silo can take more, which the 20 % of free memory left aside covers).
pub const ENSEMBLE_GRID_BYTES_PER_GRAIN: usize = 3 * 3 * (4 + 4 * abi::CELL_CAP);

/// One observation of every silo at once [bytes a grain]: the wall-contact list (three
/// entries a grain: wall, position, normal and tangential force) and ψ6's partial sums (five).
pub const ENSEMBLE_OBSERVE_BYTES_PER_GRAIN: usize = 3 * (4 + 3 * 8) + 5 * 8;

/// Free and total memory of device `ordinal` [bytes], as the driver reports them with its
/// primary context open (the context's own memory already taken). Never panics.
pub fn device_memory(ordinal: usize) -> Result<(usize, usize), String> {
    // SAFETY: only probes whether the driver library can be loaded.
    if !unsafe { cudarc::driver::sys::is_culib_present() } {
        return Err("no CUDA driver (libcuda) found on this machine".into());
    }
    let ctx = cudarc::driver::CudaContext::new(ordinal)
        .map_err(|e| format!("cannot open GPU {ordinal}: {e}"))?;
    ctx.mem_get_info()
        .map_err(|e| format!("cannot query GPU {ordinal}'s memory: {e}"))
}

/// Whether a CUDA driver and at least one device are present (never panics).
pub fn device_available() -> Result<String, String> {
    // SAFETY: only probes whether the driver library can be loaded.
    if !unsafe { cudarc::driver::sys::is_culib_present() } {
        return Err("no CUDA driver (libcuda) found on this machine".into());
    }
    match cudarc::driver::CudaContext::device_count() {
        Ok(n) if n > 0 => {
            let ctx = cudarc::driver::CudaContext::new(0)
                .map_err(|e| format!("cannot open GPU 0: {e}"))?;
            ctx.name().map_err(|e| format!("cannot query GPU 0: {e}"))
        }
        Ok(_) => Err("the CUDA driver reports no device".into()),
        Err(e) => Err(format!("the CUDA driver reports no usable device: {e}")),
    }
}

/// How many devices the driver makes visible (`CUDA_VISIBLE_DEVICES` applies); an error where
/// there is no driver (never panics).
pub fn device_count() -> Result<usize, String> {
    // SAFETY: only probes whether the driver library can be loaded.
    if !unsafe { cudarc::driver::sys::is_culib_present() } {
        return Err("no CUDA driver (libcuda) found on this machine".into());
    }
    cudarc::driver::CudaContext::device_count()
        .map(|n| n.max(0) as usize)
        .map_err(|e| format!("the CUDA driver reports no usable device: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The figures docs/outputs.md and the constants' comments quote (12 list slots, 8 grains a
    /// cell): 664 B of per-grain arrays, 1 112 B in all.
    #[test]
    fn the_memory_estimate_is_the_documented_sum() {
        assert_eq!((silo_dem::neighbor::SLOTS, abi::CELL_CAP), (12, 8));
        assert_eq!(ENSEMBLE_ARRAY_BYTES_PER_GRAIN, 664);
        assert_eq!(ENSEMBLE_BYTES_PER_GRAIN, 1_112);
    }
}
