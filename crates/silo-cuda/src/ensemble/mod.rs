//! Many independent silos in one set of device arrays, stepped by one CUDA graph.

use crate::CudaError;
pub(crate) use crate::abi::{CELL_CAP, MAX_CUTS, SiloParams};
use crate::kernels::{Variant, compile_ptx_with};
use cudarc::driver::{
    CudaContext, CudaFunction, CudaGraph, CudaSlice, CudaStream, LaunchConfig, PushKernelArg, sys,
};
use settings::*;
use silo_dem::contact::ContactForce;
use silo_dem::measure::{
    ContactFrame, Observation, ObserveRequest, Psi6, StressField, WallContact, WallForces,
    WallProfile,
};
use silo_dem::neighbor::SLOTS;
use silo_dem::{
    Backend, BaseMotion, ContactHistory, DemError, GrainState, Model, Result, Snapshot,
};
use silo_plan::StressAssignment;
use std::sync::Arc;

/// Steps captured in one CUDA graph (even: the predictor buffers ping-pong).
const GRAPH_STEPS: usize = 100;
/// Steps captured in one graph of the fused kernel: a multiple of 6, so that both the predictor
/// buffers (period 2) and the cell grids (period 3) are back where they started.
const FUSED_GRAPH_STEPS: usize = 96;
const BLOCK: u32 = 128;
/// Error record words a silo, one a kind (dem.cu's ERR_KINDS: non-finite, neighbour overflow,
/// cell overflow, escaped, too fast), and a clear word.
const ERR_KINDS: usize = 5;
const ERROR_CLEAR: u64 = u64::MAX;
/// The captured step graph, movable to another thread.
struct SendGraph(CudaGraph);

// SAFETY: CUDA graph objects may be used from any thread as long as calls on one graph are
// serialized (CUDA driver API, "Graph object thread safety"). The graph lives inside its
// CudaEnsemble and is only touched through `&mut CudaEnsemble` (launch) or its drop, so calls
// are serialized by Rust's borrow rules; an ensemble shared by the points of a sweep sits
// behind a Mutex (silo_dem::group::Lockstep). cudarc binds the context to the calling
// thread before each launch.
unsafe impl Send for SendGraph {}

/// Enough blocks of `block` threads for `threads` threads (at least one block).
fn grid(threads: usize, block: u32) -> LaunchConfig {
    LaunchConfig {
        grid_dim: ((threads as u32).div_ceil(block).max(1), 1, 1),
        block_dim: (block, 1, 1),
        shared_mem_bytes: 0,
    }
}

fn gpu_err(e: impl Into<CudaError>) -> DemError {
    e.into().into()
}

/// The kernels of one module, compiled for `variant`.
#[derive(Clone)]
struct Kernels {
    variant: Variant,
    step: CudaFunction,
    step_l2: CudaFunction,
    step_l4: CudaFunction,
    step_l8: CudaFunction,
    step_fused: CudaFunction,
    step_fused_l2: CudaFunction,
    step_fused_l4: CudaFunction,
    step_fused_l8: CudaFunction,
    coop: CudaFunction,
    persist_l2: CudaFunction,
    persist_l4: CudaFunction,
    persist_l8: CudaFunction,
    persist_flag_l2: CudaFunction,
    persist_flag_l4: CudaFunction,
    persist_vote_l2: CudaFunction,
    persist_vote_l4: CudaFunction,
    persist_defer_l2: CudaFunction,
    persist_defer_l4: CudaFunction,
    persist_every_l2: CudaFunction,
    persist_every_l4: CudaFunction,
    reload_l2: CudaFunction,
    reload_l4: CudaFunction,
    bin: CudaFunction,
    bin_due: CudaFunction,
    build: CudaFunction,
    counter: CudaFunction,
    pack: CudaFunction,
    record: CudaFunction,
    reduce: CudaFunction,
    stress: CudaFunction,
    walls: CudaFunction,
    profile: CudaFunction,
    psi6_grain: CudaFunction,
    psi6_sum: CudaFunction,
}

/// Independent silos stepped together. Every silo's grains see only their own silo (own
/// cell grid, walls, base and constants), so each silo's trajectory is bitwise the one it
/// would have alone.
pub struct CudaEnsemble {
    ctx: Arc<CudaContext>,
    stream: Arc<CudaStream>,
    k: Kernels,
    device: String,
    /// The device's ordinal (the driver's numbering of the visible devices).
    ordinal: usize,
    n: usize,
    dt: f64,
    models: Vec<Model>,
    bases: Vec<BaseMotion>,
    params: Vec<SiloParams>,
    d_params: CudaSlice<SiloParams>,
    silo_of: CudaSlice<i32>,
    pred: [CudaSlice<f64>; 2],
    scratch: CudaSlice<f64>,
    vel: CudaSlice<f64>,
    acc: CudaSlice<f64>,
    theta: CudaSlice<f64>,
    inv_mass: CudaSlice<f64>,
    inv_inertia: CudaSlice<f64>,
    mass: CudaSlice<f64>,
    inertia: CudaSlice<f64>,
    ref_pos: CudaSlice<f64>,
    ids: CudaSlice<u32>,
    len: CudaSlice<u32>,
    zeta: CudaSlice<f64>,
    wall_zeta: CudaSlice<f64>,
    /// Cell grids and rebuild flags: [0] and [1] alternate with the parity; [2] is the third
    /// of the cooperative kernel's rotation.
    cell_count: [CudaSlice<i32>; 3],
    cell_items: [CudaSlice<i32>; 3],
    total_cells: usize,
    flags: [CudaSlice<i32>; 3],
    /// The cooperative kernels' grid barrier (`dem_steps_coop`: arrivals, generation;
    /// `dem_steps_persist_*`: arrivals over the launch, in the first 32 bits, or two 64-bit words
    /// of arrivals and rebuild votes, SILO_CUDA_PERSIST_SYNC=vote).
    barrier: CudaSlice<u32>,
    /// Launch shape of the cooperative kernel, when it steps this ensemble (see [`Stepping`]).
    coop: Option<LaunchConfig>,
    /// Launch shape of the persistent kernel (`dem_steps_persist_l2`/`_l4`), when it steps this
    /// ensemble (SILO_CUDA_PERSIST; see [`Stepping::Persistent`]).
    persist: Option<LaunchConfig>,
    /// Whether the persistent kernel keeps each grain's own state in registers from step to
    /// step (`dem_steps_persist_*`) rather than loading it again (`dem_steps_reload_*`;
    /// SILO_CUDA_PERSIST_CARRY).
    persist_carry: bool,
    /// Whether the persistent kernel (carrying) bins the centres only when a rebuild is due
    /// (`dem_steps_persist_*`) rather than at every step (`dem_steps_persist_every_*`;
    /// SILO_CUDA_PERSIST_BIN).
    persist_lazy: bool,
    /// Whether the lazy persistent kernel's grid barrier carries the rebuild flag
    /// (SILO_CUDA_PERSIST_SYNC=vote) rather than each step loading it.
    persist_vote: bool,
    /// Whether the lazy persistent kernel writes each grain's velocity, acceleration and θ at its
    /// last step only (SILO_CUDA_PERSIST_DEFER).
    persist_defer: bool,
    /// Error records, [`ERR_KINDS`] words a silo (see dem.cu and [`step::first_errors`]).
    errors: CudaSlice<u64>,
    counter: CudaSlice<i64>,
    slot_force: CudaSlice<f64>,
    wall_force: CudaSlice<f64>,
    sums: CudaSlice<f64>,
    parity: usize,
    step: u64,
    /// Per silo: whether the recorded forces are not those of its current state (after an
    /// upload or a base-velocity change, until its next step or observation).
    stale: Vec<bool>,
    /// Per silo: the step at which it was switched off ([`CudaEnsemble::deactivate`]), if it
    /// was: its state's step from then on, however far the others step.
    stopped: Vec<Option<u64>>,
    /// `dem_reduce`'s per-silo sums of the current recorded forces (one reduction serves
    /// every silo's observation of a batch); cleared whenever the state or the base changes.
    sums_cache: Option<Vec<f64>>,
    /// The captured step graphs, one per starting grid `rot` (at parity 0): [`GRAPH_STEPS`]
    /// steps of the per-step kernels (always from grid 0), or [`FUSED_GRAPH_STEPS`] of the fused
    /// kernel.
    graphs: [Option<SendGraph>; 3],
    /// Whether `dem_step_fused` steps this ensemble (one kernel a step; SILO_CUDA_FUSED).
    fused: bool,
    /// With `fused`: the cell grid (index into `cell_count`, `cell_items`, `flags`) holding the
    /// centres the next step starts from and its pending rebuild flag; grid (rot + 1) % 3 is
    /// clear. 0 on the other paths.
    rot: usize,
    /// Threads per block of the per-grain kernels (SILO_CUDA_BLOCK overrides, for tuning).
    block: u32,
    /// Whether the graph path bins the centres only when a rebuild is due (`dem_bin_due`)
    /// rather than at every step (large systems; see [`LARGE_ABOVE`]).
    lazy_bin: bool,
    /// How the step kernels were compiled (register cap, gathers; by size, see [`LARGE_ABOVE`]).
    variant: Variant,
    /// Threads per grain of the force kernel (1: dem_step; 2, 4, 8: dem_step_l2, _l4, _l8).
    lanes: u32,
    /// Threads a grain of the graph that takes over should a persistent launch be refused (the
    /// lanes chosen by size; `lanes` may be more for the persistent kernel).
    graph_lanes: u32,
    /// The launch shape of the kernels that work only when a flag is set (`dem_build`,
    /// `dem_bin_due`): a thread a grain, or under SILO_CUDA_STRIDE as many blocks as the card
    /// holds at once, striding over the grains.
    flagged_cfg: LaunchConfig,
    /// Streams an observation batch spreads its measurements over (SILO_CUDA_OBSERVE_STREAMS;
    /// 1: the ensemble's own stream).
    observe_streams: usize,
    /// Those side streams, created at the first batch that needs them.
    side: Vec<Arc<CudaStream>>,
    /// Whether a download gathers the silo's rows on the GPU first (SILO_CUDA_DOWNLOAD=packed).
    packed_download: bool,
}

/// How an ensemble's steps are launched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stepping {
    /// Two kernels a step (list rebuild; forces and integration), replayed from a CUDA graph
    /// of 100 steps.
    Graph,
    /// One kernel a step (`dem_step_fused`: the rebuild and the step in one launch), replayed
    /// from a CUDA graph of 96 steps.
    Fused,
    /// One cooperative launch of `dem_steps_coop` per advance (up to 20 000 steps), one
    /// thread per grain and a grid barrier between steps; for small systems, whose steps are
    /// launch-latency-bound. `blocks` × `threads` threads.
    Cooperative {
        /// Blocks in the launch (all resident at once).
        blocks: u32,
        /// Threads a block.
        threads: u32,
    },
    /// Many steps of the one-kernel-a-step kernel with several threads a grain in one
    /// cooperative launch (`dem_steps_persist_l2`/`_l4`, up to 20 000 steps; SILO_CUDA_PERSIST),
    /// a grid barrier a step in place of a launch. `blocks` × `threads` threads.
    Persistent {
        /// Blocks in the launch (all resident at once).
        blocks: u32,
        /// Threads a block.
        threads: u32,
    },
}

impl std::fmt::Display for Stepping {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stepping::Graph => write!(f, "graph (two kernels a step)"),
            Stepping::Fused => write!(f, "graph (one kernel a step)"),
            Stepping::Cooperative { blocks, threads } => {
                write!(
                    f,
                    "cooperative ({blocks} blocks × {threads} threads, one launch an advance)"
                )
            }
            Stepping::Persistent { blocks, threads } => write!(
                f,
                "persistent ({blocks} blocks × {threads} threads, one kernel a step, many steps a launch)"
            ),
        }
    }
}

impl CudaEnsemble {
    /// Number of silos.
    pub fn silos(&self) -> usize {
        self.params.len()
    }

    /// Bytes of device memory the ensemble's own arrays hold (what `silo run` sizes ensembles
    /// with, `crate::ENSEMBLE_BYTES_PER_GRAIN`, is checked against it). Every field is named,
    /// so a field added to the ensemble does not compile here until it is counted or set aside.
    pub fn device_bytes(&self) -> usize {
        let CudaEnsemble {
            ctx: _,
            stream: _,
            k: _,
            device: _,
            ordinal: _,
            n: _,
            dt: _,
            models: _,
            bases: _,
            params: _,
            d_params,
            silo_of,
            pred,
            scratch,
            vel,
            acc,
            theta,
            inv_mass,
            inv_inertia,
            mass,
            inertia,
            ref_pos,
            ids,
            len,
            zeta,
            wall_zeta,
            cell_count,
            cell_items,
            total_cells: _,
            flags,
            barrier,
            coop: _,
            persist: _,
            persist_carry: _,
            persist_lazy: _,
            persist_vote: _,
            persist_defer: _,
            errors,
            counter,
            slot_force,
            wall_force,
            sums,
            parity: _,
            step: _,
            stale: _,
            stopped: _,
            sums_cache: _,
            graphs: _,
            fused: _,
            rot: _,
            block: _,
            lazy_bin: _,
            variant: _,
            lanes: _,
            graph_lanes: _,
            flagged_cfg: _,
            observe_streams: _,
            side: _,
            packed_download: _,
        } = self;
        [
            d_params.num_bytes(),
            silo_of.num_bytes(),
            pred.iter().map(CudaSlice::num_bytes).sum(),
            scratch.num_bytes(),
            vel.num_bytes(),
            acc.num_bytes(),
            theta.num_bytes(),
            inv_mass.num_bytes(),
            inv_inertia.num_bytes(),
            mass.num_bytes(),
            inertia.num_bytes(),
            ref_pos.num_bytes(),
            ids.num_bytes(),
            len.num_bytes(),
            zeta.num_bytes(),
            wall_zeta.num_bytes(),
            cell_count.iter().map(CudaSlice::num_bytes).sum(),
            cell_items.iter().map(CudaSlice::num_bytes).sum(),
            flags.iter().map(CudaSlice::num_bytes).sum(),
            barrier.num_bytes(),
            errors.num_bytes(),
            counter.num_bytes(),
            slot_force.num_bytes(),
            wall_force.num_bytes(),
            sums.num_bytes(),
        ]
        .iter()
        .sum()
    }

    /// GPU name.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Steps taken.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Silo-local index of a global grain index.
    fn local(&self, g: i32) -> usize {
        let g = g as usize;
        self.params
            .iter()
            .rev()
            .find(|p| p.grain0 as usize <= g)
            .map(|p| g - p.grain0 as usize)
            .unwrap_or(g)
    }

    fn range(&self, silo: usize) -> std::ops::Range<usize> {
        let p = &self.params[silo];
        p.grain0 as usize..(p.grain0 + p.count) as usize
    }

    /// A silo's base motion.
    pub fn base(&self, silo: usize) -> BaseMotion {
        self.bases[silo]
    }

    /// Waits for all queued work (for timing).
    pub fn synchronize(&self) -> Result<()> {
        self.stream.synchronize().map_err(gpu_err)
    }

    /// Starts (`true`) or stops the CUDA profiler's collection, so that a profiler started
    /// with collection off (`ncu --profile-from-start off`) records only what lies between
    /// (benchmarks). Without a profiler attached it does nothing.
    pub fn profiler(&self, on: bool) -> Result<()> {
        self.stream.context().bind_to_thread().map_err(gpu_err)?;
        // SAFETY: both calls take no arguments and act on the context bound just above.
        let r = unsafe {
            if on {
                cudarc::driver::sys::cuProfilerStart()
            } else {
                cudarc::driver::sys::cuProfilerStop()
            }
        };
        r.result().map_err(gpu_err)
    }

    /// How the steps are launched (diagnostics).
    pub fn stepping(&self) -> Stepping {
        if let Some(c) = self.persist {
            return Stepping::Persistent {
                blocks: c.grid_dim.0,
                threads: c.block_dim.0,
            };
        }
        match self.coop {
            Some(c) => Stepping::Cooperative {
                blocks: c.grid_dim.0,
                threads: c.block_dim.0,
            },
            None if self.fused => Stepping::Fused,
            None => Stepping::Graph,
        }
    }

    /// The GPU and, where it is not the graph with per-step binning, how this ensemble is
    /// stepped: what `device()` of `Group` and `Backend` report, so a run's manifest records
    /// the launch path its numbers came from.
    pub(super) fn device_and_stepping(&self) -> String {
        let mut s = self.device.clone();
        if self.coop.is_some() || self.fused || self.persist.is_some() {
            s += &format!("; {}", self.stepping());
        }
        if self.bins_lazily() {
            s += "; lazy binning";
        }
        if self.persist.is_some() && !self.persist_carry {
            s += "; state reloaded every step";
        }
        if self.persist.is_some() && self.persist_carry && self.persist_lazy {
            if !self.persist_vote {
                s += "; rebuild flag loaded";
            }
            if !self.persist_defer {
                s += "; own state written every step";
            }
        }
        if self.variant.maxreg > 0 {
            s += &format!("; {} registers", self.variant.maxreg);
        }
        if self.lanes > 1 {
            s += &format!("; {} threads a grain", self.lanes);
        }
        s
    }

    /// Whether the centres are binned only when a rebuild is due: on the graph path (`lazy_bin`)
    /// or by the persistent kernel (SILO_CUDA_PERSIST_BIN=due, with its state carried).
    fn bins_lazily(&self) -> bool {
        self.lazy_bin || (self.persist.is_some() && self.persist_carry && self.persist_lazy)
    }

    /// The launch path and the step kernels' variant in one line (benchmarks' diagnostics):
    /// e.g. `graph (two kernels a step), lazy binning, 80 registers, vector gathers`.
    pub fn path(&self) -> String {
        format!(
            "{}, {}, {}, {} gathers",
            self.stepping(),
            if self.bins_lazily() {
                "lazy binning"
            } else {
                "binning every step"
            },
            match self.variant.maxreg {
                0 => "registers uncapped".to_string(),
                r => format!("{r} registers"),
            },
            match self.variant.gather {
                crate::kernels::Gather::Scalar => "scalar",
                crate::kernels::Gather::Vector => "vector",
                crate::kernels::Gather::Ahead => "ahead",
            }
        ) + &if self.lanes > 1 {
            format!(", {} threads a grain", self.lanes)
        } else {
            String::new()
        } + if self.variant.hoist {
            ", loads hoisted"
        } else {
            ""
        } + if self.variant.pdl {
            ", dependent launches"
        } else {
            ""
        } + if self.flagged_cfg.grid_dim.0 < self.cfg().grid_dim.0 {
            ", strided flag kernels"
        } else {
            ""
        }
    }

    /// Number of cells in all grids (diagnostics).
    pub fn cells(&self) -> usize {
        let _ = &self.ctx;
        self.total_cells
    }
}

mod backend;
mod compact;
mod observe;
mod settings;
mod step;
mod upload;

pub use backend::CudaBackend;
pub use compact::CudaGroup;
pub use settings::Compaction;
