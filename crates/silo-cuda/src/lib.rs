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

pub use ensemble::{CudaBackend, CudaEnsemble, Stepping};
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
