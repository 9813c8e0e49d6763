//! The CUDA backend's tuning variables (SILO_CUDA_*), read when an ensemble is built: launch
//! shapes, the cooperative kernel, lazy binning, the step kernels' variant (register cap,
//! gathers). A value outside the documented ones is an error that names the values it can take.
//!
//! `auto` chooses by the system's size (grains of all silos): up to [`AHEAD_UP_TO`] a step is
//! latency-bound (gathers loaded ahead); above [`LARGE_ABOVE`] bandwidth-bound (vector gathers,
//! lazy binning, the register cap [`LARGE_MAXREG`]); up to [`LANES_UP_TO`] [`AUTO_LANES`]
//! threads a grain in one kernel a step ([`FUSED_LANES_UP_TO`]); one kernel a step up to
//! [`FUSED_UP_TO`] where a thread a grain is asked for.
//! Where a variable is unset, its default is what has passed the GPU physics tests on a card
//! and measured faster there (the `*_DEFAULT` constants below): auto (the persistent kernel,
//! SILO_CUDA_PERSIST, for small systems), except the cooperative kernel (SILO_CUDA_COOP: off).
//! docs/performance.md has the measurements behind each.

use crate::CudaError;
use crate::kernels::{Gather, Variant};

/// Largest system (grains, all silos) stepped by the cooperative kernel unless SILO_CUDA_COOP=1:
/// below it a step is latency-bound and one launch per advance beats two graph nodes per step.
pub(super) const COOP_MAX_GRAINS: usize = 32_768;
/// Above this many grains (all silos) a system is "large": its centres are binned only when a
/// rebuild is due (SILO_CUDA_BIN=auto), its step kernels capped at [`LARGE_MAXREG`] registers
/// (SILO_CUDA_MAXREG=auto) and its gathers 16-byte vectors (SILO_CUDA_GATHER=auto). There the
/// binning's atomics and scattered stores are a noticeable share of a step's memory traffic and
/// most steps rebuild nothing, and more resident warps hide more of the gathers' latency; below
/// it the third kernel node a step (dem_bin_due) costs more than it saves. Measured on an H200:
/// 64 000 grains 10.72 µs lazy against 10.27–10.41 every step (2026-12-22); 24 silos of 4 000
/// (96 000 grains, the campaign's size) 15.74 µs on the whole path against 17.66 on the
/// defaults below it (lazy binning alone 17.23, 80 registers and vector gathers alone 16.22;
/// best of three, spreads ≤ 0.6 %, equal kinetic energies; 2026-12-24). Between the two sizes
/// nothing was measured: the bound is their middle.
pub(super) const LARGE_ABOVE: usize = 81_920;
/// Register cap of the step kernels of a large system (SILO_CUDA_MAXREG=auto): 1 024 000 grains
/// on an H200, lazy binning: 163.2 µs a step uncapped, 148.0 at 96, 146.5 at 80, 168.8 at 64.
pub(super) const LARGE_MAXREG: u32 = 80;
/// Most steps in one cooperative launch (longer advances are split).
pub(super) const COOP_STEPS: u64 = 20_000;
/// Threads per block of the cooperative kernel (SILO_CUDA_COOP_BLOCK overrides, for tuning).
pub(super) const COOP_BLOCK: u32 = 64;

/// A launch path that is never, always, or by size taken (SILO_CUDA_COOP, SILO_CUDA_FUSED: 0, 1
/// or auto).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Switch {
    /// Never (0).
    Off,
    /// Always (1; the cooperative kernel where all its blocks fit on the GPU at once).
    On,
    /// For systems of at most `up_to` grains (auto): [`COOP_MAX_GRAINS`] for the cooperative
    /// kernel, [`FUSED_UP_TO`] for the fused one.
    Auto {
        /// Largest system (grains, all silos) that takes the path.
        up_to: usize,
    },
    /// For systems of at least `from` grains (auto, for a path that wins on large systems:
    /// [`STRIDE_FROM`]).
    From {
        /// Smallest system (grains, all silos) that takes the path.
        from: usize,
    },
}

impl Switch {
    /// Whether an ensemble of `grains` takes the path.
    pub(super) fn wanted(self, grains: usize) -> bool {
        match self {
            Switch::Off => false,
            Switch::On => true,
            Switch::Auto { up_to } => grains <= up_to,
            Switch::From { from } => grains >= from,
        }
    }
}

/// When the graph path bins the centres (SILO_CUDA_BIN: every, due or auto).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum BinSetting {
    /// At every step, in dem_step.
    Every,
    /// Only when a rebuild is due, in dem_bin_due.
    Due,
    /// Due above [`LARGE_ABOVE`] grains, every step below.
    Auto,
}

impl BinSetting {
    /// Whether an ensemble of `grains` bins lazily.
    pub(super) fn lazy(self, grains: usize) -> bool {
        match self {
            BinSetting::Every => false,
            BinSetting::Due => true,
            BinSetting::Auto => grains > LARGE_ABOVE,
        }
    }
}

/// The step kernels' register cap (SILO_CUDA_MAXREG: 0, a multiple of 8 from 32 to 248, or auto).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum MaxRegSetting {
    /// This cap for every system (0: none).
    Fixed(u32),
    /// [`LARGE_MAXREG`] above [`LARGE_ABOVE`] grains, none below (a cap that fits the
    /// 96 000-grain ensemble in one wave measured slower: docs/performance.md).
    Auto,
}

impl MaxRegSetting {
    /// The cap for an ensemble of `grains` (0: none).
    pub(super) fn cap(self, grains: usize) -> u32 {
        match self {
            MaxRegSetting::Fixed(r) => r,
            MaxRegSetting::Auto if grains > LARGE_ABOVE => LARGE_MAXREG,
            MaxRegSetting::Auto => 0,
        }
    }
}

/// Largest system (grains, all silos) whose gathers are loaded ahead by default: an NVIDIA H200,
/// 2026-12-23, best of three alternated against the scalar gathers on the same state: 4 000
/// grains 6.98 against 8.00 µs a step, 16 000 grains 7.39 against 8.19; at 64 000 grains ahead
/// lost (12.52 against 11.89: more registers, fewer resident warps where bandwidth limits).
pub(super) const AHEAD_UP_TO: usize = 32_768;

/// How dem_step gathers its partners (SILO_CUDA_GATHER: scalar, vector, ahead or auto).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum GatherSetting {
    /// This way for every system.
    Fixed(Gather),
    /// Ahead up to [`AHEAD_UP_TO`] grains, scalar up to [`LARGE_ABOVE`], vector above (the
    /// large systems' path with lazy binning and the register cap). The default.
    Auto,
}

impl GatherSetting {
    /// How an ensemble of `grains` gathers.
    pub(super) fn gather(self, grains: usize) -> Gather {
        match self {
            GatherSetting::Fixed(g) => g,
            GatherSetting::Auto if grains <= AHEAD_UP_TO => Gather::Ahead,
            GatherSetting::Auto if grains > LARGE_ABOVE => Gather::Vector,
            GatherSetting::Auto => Gather::Scalar,
        }
    }
}

/// The setting used where SILO_CUDA_COOP is unset: off until the cooperative kernel has passed
/// the GPU tests on a card (scripts/gpu-run.sh tests-coop); then Auto.
const COOP_DEFAULT: Switch = Switch::Off;
/// Largest system (grains, all silos) stepped by one kernel a step (dem_step_fused) by default.
/// An NVIDIA H200, 2026-12-24, best of three alternated on the same settled state: a lone
/// 4 000-grain silo 6.61 against 7.03 µs a step with two kernels; 16 copies of it (64 000
/// grains) 11.45 against 11.28 (slower: the rebuild's registers in the step kernel cost more
/// than the launch it saves once the card is full). Between them it was not measured.
pub(super) const FUSED_UP_TO: usize = 8_192;
/// The setting used where SILO_CUDA_FUSED is unset: one kernel a step up to [`FUSED_UP_TO`]
/// grains with a thread a grain and up to [`FUSED_LANES_UP_TO`] with several
/// ([`fused_wanted`]). The physics suite passed with SILO_CUDA_FUSED=1 on an H200, 2026-12-24,
/// with a thread a grain, and with 4 threads a grain once errors were kept per silo (the
/// failing-point test had told the error of a later step: scripts/gpu-run.sh issue27l).
const FUSED_DEFAULT: Switch = Switch::Auto { up_to: FUSED_UP_TO };
/// The settings used where SILO_CUDA_BIN, SILO_CUDA_MAXREG and SILO_CUDA_GATHER are unset:
/// auto — gathers ahead up to [`AHEAD_UP_TO`] grains, scalar above, and the large systems' path
/// above [`LARGE_ABOVE`] (lazy binning, 80 registers, vector gathers: 1.23× at 1 024 000 grains
/// on an H200, 2026-12-23; the physics suite passed on it, forced on every system, on an H200,
/// 2026-12-24).
const BIN_DEFAULT: BinSetting = BinSetting::Auto;
const MAXREG_DEFAULT: MaxRegSetting = MaxRegSetting::Auto;
const GATHER_DEFAULT: GatherSetting = GatherSetting::Auto;

/// Reads a [`Switch`] variable `name` (None: unset, `default`); `auto` is what `auto` takes
/// (up to or from a size); `values` describes 0, 1 and auto in the error for any other value.
fn switch_setting(
    name: &str,
    v: Option<&str>,
    default: Switch,
    auto: Switch,
    values: &str,
) -> std::result::Result<Switch, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(default),
        Some("0") | Some("off") => Ok(Switch::Off),
        Some("1") | Some("on") => Ok(Switch::On),
        Some("auto") => Ok(auto),
        Some(other) => Err(CudaError::Setting(format!("{name}={other}: use {values}"))),
    }
}

/// Reads SILO_CUDA_COOP's value (None: unset).
pub(super) fn coop_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_COOP",
        v,
        COOP_DEFAULT,
        Switch::Auto {
            up_to: COOP_MAX_GRAINS,
        },
        "0 (never the cooperative kernel), 1 (whenever it fits) or auto (small systems)",
    )
}

/// Largest system (grains, all silos) stepped by the persistent kernel (`dem_steps_persist_l2`/
/// `_l4`: many steps of the one-kernel-a-step kernel in one cooperative launch, a grid barrier a
/// step) under SILO_CUDA_PERSIST=auto: the one-kernel-a-step path with several threads a grain
/// and hoisted loads ([`HOIST_UP_TO`]); larger systems do not fit the card at once anyway.
pub(super) const PERSIST_UP_TO: usize = HOIST_UP_TO;
/// Grains a block of the persistent kernel where SILO_CUDA_PERSIST_BLOCK is unset: a block has
/// 32 × its threads a grain (64 threads with 2 a grain, 128 with 4, 256 with 8). On an NVIDIA
/// H200 and an H100, 2026-12-25, a lone settled 4 000-grain silo, best of three alternated
/// (docs/performance.md, "thirteenth session"): 2 a grain, 32/64/128 threads 4.59/4.50/4.55 µs a
/// step (H200); 4 a grain, 64/128/256 threads 3.43/3.29/3.54 (H200); 8 a grain, 64/128/256
/// threads 3.89/3.34/3.04 (H100; 512 do not fit the card at once).
pub(super) const PERSIST_GRAINS_A_BLOCK: u32 = 32;
/// Threads a block of the persistent kernel with `lanes` threads a grain: SILO_CUDA_PERSIST_BLOCK
/// where set (`setting`), else [`PERSIST_GRAINS_A_BLOCK`] grains' worth.
pub(super) fn persist_block(setting: Option<u32>, lanes: u32) -> u32 {
    setting.unwrap_or(PERSIST_GRAINS_A_BLOCK * lanes.max(1))
}
/// Threads a grain tried first by the persistent kernel under SILO_CUDA_LANES=auto: eight
/// (`dem_steps_persist_l8`) where all its blocks fit on the card at once — on an H100 (132
/// multiprocessors, one 256-thread block each at 225 registers a thread) up to 4 224 grains —
/// else [`AUTO_LANES`]. On an NVIDIA H100, 2026-12-25, a lone settled 4 000-grain silo, best of
/// three alternated, kinetic energies equal to the last digit: 3.044 µs a step against 3.349
/// with four threads a grain (128 a block) and 3.924 on the one-kernel-a-step graph; the physics
/// suite (24 of 24) and silo_cuda's GPU tests (14 of 14) passed with SILO_CUDA_PERSIST=1
/// SILO_CUDA_LANES=8 forced on every system (gpu-run.sh issue27z4).
pub(super) const PERSIST_AUTO_LANES: u32 = 8;

/// The threads a grain an ensemble of `grains` tries, in order, for the persistent kernel, given
/// SILO_CUDA_LANES (`lanes`, resolved for this size: `chosen`) and SILO_CUDA_PERSIST: under
/// auto lanes a small system that the persistent kernel would step tries
/// [`PERSIST_AUTO_LANES`] first, then `chosen`; otherwise `chosen` only.
pub(super) fn persist_lanes(
    lanes: LanesSetting,
    persist: Switch,
    grains: usize,
    chosen: u32,
) -> Vec<u32> {
    let mut order = Vec::with_capacity(2);
    if lanes == LanesSetting::Auto
        && chosen > 1
        && persist.wanted(grains)
        && chosen != PERSIST_AUTO_LANES
    {
        order.push(PERSIST_AUTO_LANES);
    }
    order.push(chosen);
    order
}
/// The setting used where SILO_CUDA_PERSIST is unset: auto (systems of at most
/// [`PERSIST_UP_TO`] grains). On an NVIDIA H200, 2026-12-25, best of three alternated on the same
/// settled state, kinetic energies equal to the last digit (docs/performance.md, "thirteenth
/// session"): a lone 4 000-grain silo 3.294 µs a step against 3.890 on the one-kernel-a-step graph
/// (1.18×), 2 × 4 000 3.851 against 4.482 (1.16×); forced on every system, the physics suite
/// (24 of 24) and silo_cuda's GPU tests (14 of 14) passed on this kernel (gpu-run.sh issue27z3).
const PERSIST_DEFAULT: Switch = Switch::Auto {
    up_to: PERSIST_UP_TO,
};

/// Reads SILO_CUDA_PERSIST's value (None: unset): whether a small system on the one-kernel-a-step
/// path with several threads a grain steps many steps a launch (the persistent kernel).
pub(super) fn persist_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_PERSIST",
        v,
        PERSIST_DEFAULT,
        Switch::Auto {
            up_to: PERSIST_UP_TO,
        },
        &format!(
            "0 (a launch a step), 1 (many steps a launch, a grid barrier a step, wherever the one-kernel-a-step path with several threads a grain is taken and all its blocks fit on the card) or auto (for systems of at most {PERSIST_UP_TO} grains)"
        ),
    )
}

/// A two-way setting `name` whose value `v` (None or empty: unset, true) is one of `yes` (true) or
/// `no` (false); anything else is an error that names both, with what each does (`help`: "use …").
fn two_way_setting(
    name: &str,
    v: Option<&str>,
    yes: &[&str],
    no: &[&str],
    help: &str,
) -> std::result::Result<bool, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(true),
        Some(w) if yes.contains(&w) => Ok(true),
        Some(w) if no.contains(&w) => Ok(false),
        Some(other) => Err(CudaError::Setting(format!("{name}={other}: {help}"))),
    }
}

/// Reads SILO_CUDA_PERSIST_CARRY (None: unset, 1): whether the persistent kernel keeps each
/// grain's own state in registers from step to step (1) or loads it again every step (0).
pub(super) fn carry_setting(v: Option<&str>) -> std::result::Result<bool, CudaError> {
    two_way_setting(
        "SILO_CUDA_PERSIST_CARRY",
        v,
        &["1", "on"],
        &["0", "off"],
        "use 1 (the persistent kernel keeps each grain's own state in registers from step to step) or 0 (it loads it again at every step)",
    )
}

/// Reads SILO_CUDA_PERSIST_BIN (None: unset, due): whether the persistent kernel (carrying) bins
/// the centres only when a rebuild is due (true) or at every step (false).
pub(super) fn persist_bin_setting(v: Option<&str>) -> std::result::Result<bool, CudaError> {
    two_way_setting(
        "SILO_CUDA_PERSIST_BIN",
        v,
        &["due"],
        &["every"],
        "use due (the persistent kernel bins the centres only when a rebuild is due) or every (at every step)",
    )
}

/// Reads SILO_CUDA_PERSIST_SYNC (None: unset, vote): whether the lazy persistent kernel learns of
/// a rebuild from its grid barrier (true: each block votes as it arrives) or by loading the
/// rebuild flag after it (false).
pub(super) fn persist_sync_setting(v: Option<&str>) -> std::result::Result<bool, CudaError> {
    two_way_setting(
        "SILO_CUDA_PERSIST_SYNC",
        v,
        &["vote"],
        &["flag"],
        "use vote (the persistent kernel's grid barrier carries the rebuild flag) or flag (each step loads the flag after the barrier)",
    )
}

/// Reads SILO_CUDA_PERSIST_DEFER (None: unset, 1): whether the lazy persistent kernel writes each
/// grain's velocity, acceleration and θ at its last step only (1) or at every step (0).
pub(super) fn persist_defer_setting(v: Option<&str>) -> std::result::Result<bool, CudaError> {
    two_way_setting(
        "SILO_CUDA_PERSIST_DEFER",
        v,
        &["1", "on"],
        &["0", "off"],
        "use 1 (the persistent kernel writes each grain's velocity, acceleration and rotation at its last step only) or 0 (at every step)",
    )
}

/// Largest system (grains, all silos) whose per-step kernels are programmatic dependent
/// launches and whose one-kernel-a-step kernels hoist their loads, under SILO_CUDA_PDL=auto and
/// SILO_CUDA_HOIST=auto. An NVIDIA H200, 2026-12-24, best of three alternated on the same settled
/// state, kinetic energies equal to the last digit (docs/performance.md, "seventh session"):
/// hoisted loads 4 000 grains 4.175 against 5.238 µs a step, 8 000 4.740 against 5.478, but
/// 16 000 8.434 against 6.294 (more registers a thread: the 64 000 threads no longer fit the card
/// at once); PDL with hoisted loads at 4 000 grains 3.893 against 4.175, PDL alone 5.136 against
/// 5.237 at 4 000, even at 8 000 and 16 000, and 16.83 against 15.71 at 96 000 (the large
/// systems' three kernels a step). Both together against neither, on the final code: 4 000
/// grains 3.880 against 5.178 µs, 8 000 4.480 against 5.458.
pub(super) const HOIST_UP_TO: usize = 8_192;

/// The setting used where SILO_CUDA_PDL is unset (the physics suite and silo_cuda's GPU tests
/// passed under PDL on every system, 22/22 and 11/11 on an H200, 2026-12-24).
const PDL_DEFAULT: Switch = Switch::Auto { up_to: HOIST_UP_TO };

/// Reads SILO_CUDA_PDL's value (None: unset): whether the per-step kernels' launches are
/// programmatic dependent launches (the next kernel's blocks scheduled while the last runs).
pub(super) fn pdl_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_PDL",
        v,
        PDL_DEFAULT,
        Switch::Auto { up_to: HOIST_UP_TO },
        &format!(
            "0 (each step kernel launched when the last has ended), 1 (programmatic dependent launch of the per-step kernels, sm_90) or auto (for systems of at most {HOIST_UP_TO} grains)"
        ),
    )
}

/// The setting used where SILO_CUDA_HOIST is unset (the physics suite and silo_cuda's GPU tests
/// passed with hoisted loads on every system, 22/22 and 11/11 on an H200, 2026-12-24).
const HOIST_DEFAULT: Switch = Switch::Auto { up_to: HOIST_UP_TO };

/// Reads SILO_CUDA_HOIST's value (None: unset): whether the one-kernel-a-step kernels with
/// several threads a grain (`dem_step_fused_l2`/`_l4`) issue all their independent loads at once
/// at their top (the list, the grain's own row and state, then the partner rows with the silo's
/// parameters) rather than where each value is first used.
pub(super) fn hoist_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_HOIST",
        v,
        HOIST_DEFAULT,
        Switch::Auto { up_to: HOIST_UP_TO },
        &format!(
            "0 (each load where its value is first used), 1 (the small systems' one-kernel-a-step kernels issue their independent loads at once) or auto (for systems of at most {HOIST_UP_TO} grains)"
        ),
    )
}

/// Smallest system (grains, all silos) whose `dem_build` and `dem_bin_due` run on a grid of the
/// card's size, striding over the grains, under SILO_CUDA_STRIDE=auto (the default). On an NVIDIA
/// H100, 2026-12-24, tiled settled 64 000-grain columns, best of three alternated, spreads ≤ 0.7 %,
/// kinetic energies equal to the last digit (docs/performance.md, "ninth session"): 64 000 grains
/// even (12.50–12.65 µs a step with it against 12.56–12.65), 128 000 28.80–28.82 against
/// 28.98–29.01 (1.006×), 256 000 53.92–53.95 against 55.30–55.31 (1.025×), 512 000 102.84–102.86
/// against 106.45–106.46 (1.035×), 1 024 000 199.38–199.39 against 207.44–207.46 (1.040×); on an
/// H200 24 × 4 000 grains (the campaign's size) 15.83–15.88 against 15.66–15.77 (0.99×). The
/// physics suite and silo_cuda's GPU tests passed with it forced on every system (22/22, 12/12,
/// H100, 2026-12-24).
pub(super) const STRIDE_FROM: usize = 128_000;

/// The setting used where SILO_CUDA_STRIDE is unset: auto, from [`STRIDE_FROM`] grains.
const STRIDE_DEFAULT: Switch = Switch::From { from: STRIDE_FROM };

/// Reads SILO_CUDA_STRIDE's value (None: unset): whether `dem_build` and `dem_bin_due` run on
/// as many blocks as the card holds at once, striding over the grains, rather than on a thread
/// a grain (the two kernels that, with no rebuild or binning due, only read a flag: at a million
/// grains they launched 8 000 blocks each to do so).
pub(super) fn stride_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_STRIDE",
        v,
        STRIDE_DEFAULT,
        Switch::From { from: STRIDE_FROM },
        &format!(
            "0 (dem_build and dem_bin_due on a thread a grain), 1 (on a grid of the card's size, striding over the grains) or auto (striding from {STRIDE_FROM} grains)"
        ),
    )
}

/// Smallest system (grains, all silos) whose `dem_step` prefetches under SILO_CUDA_PREFETCH=auto,
/// the default. On two NVIDIA H200s, 2026-12-25, tiled settled 64 000-grain columns (24 tiled
/// 4 000-grain columns for 96 000; 24 silos of 4 000), best of three alternated, spreads ≤ 0.9 %,
/// kinetic energies equal to the last digit in every pair (docs/performance.md, "eleventh
/// session"): 1 024 000 grains 143.65 µs a step against 160.21 (1.115×; 143.05 against 157.68,
/// 1.102×, on the second card), 512 000 78.55 against 84.06 (1.070×; 78.29 against 82.66),
/// 256 000 44.77 against 45.87 (1.025×; 44.65 against 45.19), but 128 000 26.40 against 24.66
/// (0.934×), 96 000 15.89 against 14.91 (0.94×), 24 × 4 000 17.18 against 15.72 (0.92×), 64 000
/// 12.44 against 12.03 (0.97×). The physics suite and silo_cuda's GPU tests passed with it forced
/// on every system (24/24, 16/16).
pub(super) const PREFETCH_FROM: usize = 256_000;

/// The setting used where SILO_CUDA_PREFETCH is unset: auto, from [`PREFETCH_FROM`] grains.
const PREFETCH_DEFAULT: Switch = Switch::From {
    from: PREFETCH_FROM,
};

/// Reads SILO_CUDA_PREFETCH's value (None: unset): whether `dem_step` prefetches its first list
/// slots and its own state at its top.
pub(super) fn prefetch_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_PREFETCH",
        v,
        PREFETCH_DEFAULT,
        PREFETCH_DEFAULT,
        &format!(
            "0 (dem_step loads each line when it needs it), 1 (dem_step prefetches its first list slots and its own state at its top) or auto (from {PREFETCH_FROM} grains)"
        ),
    )
}

/// Streams an observation batch spreads its measurements' kernels over where
/// SILO_CUDA_OBSERVE_STREAMS is unset. A campaign's field sample observes every point at once,
/// and one silo's measurement kernels are small grids (a stress field of 20 cells across: one
/// block a row, a few dozen blocks), which one stream runs one after another on a card of 132
/// multiprocessors. Eight was chosen, not established: on an NVIDIA H100, 2026-12-25, the
/// campaign's tables were byte-identical with 8 and 1 and to the previous build's, observing
/// 4 % of the ensemble's wall with 8 against 5 % with 1 (whole percents), the walls within the
/// lease's spread (docs/performance.md, "tenth session").
pub(super) const OBSERVE_STREAMS_DEFAULT: usize = 8;
/// Most streams an observation batch may use.
pub(super) const OBSERVE_STREAMS_MAX: usize = 32;

/// Reads SILO_CUDA_OBSERVE_STREAMS (None: unset): 1 (every measurement on the ensemble's own
/// stream, in turn) up to [`OBSERVE_STREAMS_MAX`].
pub(super) fn observe_streams_setting(v: Option<&str>) -> std::result::Result<usize, CudaError> {
    let Some(v) = v.map(str::trim).filter(|v| !v.is_empty()) else {
        return Ok(OBSERVE_STREAMS_DEFAULT);
    };
    match v.parse::<usize>() {
        Ok(k) if (1..=OBSERVE_STREAMS_MAX).contains(&k) => Ok(k),
        _ => Err(CudaError::Setting(format!(
            "SILO_CUDA_OBSERVE_STREAMS={v}: use a number of streams from 1 (every measurement of an observation batch on the ensemble's own stream, one after another) to {OBSERVE_STREAMS_MAX}"
        ))),
    }
}

/// Whether a download gathers a silo's rows on the GPU and copies them back at once where
/// SILO_CUDA_DOWNLOAD is unset: not until it has passed the GPU physics tests on a card (every
/// checkpoint, snapshot and final state is a download) and measured faster there.
const PACKED_DOWNLOAD_DEFAULT: bool = false;

/// Reads SILO_CUDA_DOWNLOAD (None: unset): `planes` (each array, and each list plane, copied
/// back on its own) or `packed` (gathered on the GPU into two staging buffers, two copies
/// back); whether it is `packed`.
pub(super) fn download_setting(v: Option<&str>) -> std::result::Result<bool, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(PACKED_DOWNLOAD_DEFAULT),
        Some("planes") => Ok(false),
        Some("packed") => Ok(true),
        Some(other) => Err(CudaError::Setting(format!(
            "SILO_CUDA_DOWNLOAD={other}: use planes (a download copies each array and list plane back on its own) or packed (gathered on the GPU, two copies back)"
        ))),
    }
}

/// Reads SILO_CUDA_FUSED's value (None: unset).
pub(super) fn fused_setting(v: Option<&str>) -> std::result::Result<Switch, CudaError> {
    switch_setting(
        "SILO_CUDA_FUSED",
        v,
        FUSED_DEFAULT,
        Switch::Auto { up_to: FUSED_UP_TO },
        &format!(
            "0 (two kernels a step), 1 (one kernel a step, dem_step_fused and its lanes variants) or auto (one kernel a step up to {FUSED_UP_TO} grains with a thread a grain, {FUSED_LANES_UP_TO} with several)"
        ),
    )
}

/// Reads SILO_CUDA_BIN's value (None: unset).
pub(super) fn bin_setting(v: Option<&str>) -> std::result::Result<BinSetting, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(BIN_DEFAULT),
        Some("every") => Ok(BinSetting::Every),
        Some("due") => Ok(BinSetting::Due),
        Some("auto") => Ok(BinSetting::Auto),
        Some(other) => Err(CudaError::Setting(format!(
            "SILO_CUDA_BIN={other}: use every (bin at every step), due (only when a rebuild is due) or auto (due for large systems)"
        ))),
    }
}

/// Reads a block size variable (SILO_CUDA_BLOCK, SILO_CUDA_COOP_BLOCK, SILO_CUDA_PERSIST_BLOCK;
/// None: unset).
pub(super) fn block_setting(
    name: &str,
    v: Option<&str>,
    default: u32,
    allowed: &[u32],
) -> std::result::Result<u32, CudaError> {
    let Some(v) = v.map(str::trim).filter(|v| !v.is_empty()) else {
        return Ok(default);
    };
    match v.parse::<u32>() {
        Ok(b) if allowed.contains(&b) => Ok(b),
        _ => Err(CudaError::Setting(format!(
            "{name}={v}: threads per block must be one of {allowed:?}"
        ))),
    }
}

/// Reads SILO_CUDA_MAXREG (None: unset): the register cap of the step kernels, 0 (the
/// compiler's choice), a multiple of 8 from 32 to 248, or auto (by size).
pub(super) fn maxreg_setting(v: Option<&str>) -> std::result::Result<MaxRegSetting, CudaError> {
    let Some(v) = v.map(str::trim).filter(|v| !v.is_empty()) else {
        return Ok(MAXREG_DEFAULT);
    };
    if v == "auto" {
        return Ok(MaxRegSetting::Auto);
    }
    match v.parse::<u32>() {
        Ok(r) if r == 0 || ((32..=248).contains(&r) && r % 8 == 0) => Ok(MaxRegSetting::Fixed(r)),
        _ => Err(CudaError::Setting(format!(
            "SILO_CUDA_MAXREG={v}: use auto (a cap for large systems), 0 (no cap) or a multiple of 8 from 32 to 248 (registers per thread of dem_step and dem_build)"
        ))),
    }
}

/// Reads SILO_CUDA_GATHER (None: unset).
pub(super) fn gather_setting(v: Option<&str>) -> std::result::Result<GatherSetting, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(GATHER_DEFAULT),
        Some("auto") => Ok(GatherSetting::Auto),
        Some("scalar") => Ok(GatherSetting::Fixed(Gather::Scalar)),
        Some("vector") => Ok(GatherSetting::Fixed(Gather::Vector)),
        Some("ahead") => Ok(GatherSetting::Fixed(Gather::Ahead)),
        Some(other) => Err(CudaError::Setting(format!(
            "SILO_CUDA_GATHER={other}: use scalar (plain pointers, scalar loads), vector (restricted pointers, 16-byte row loads), ahead (vector, the next list slot loaded while one is evaluated) or auto (ahead for small systems, vector for large ones)"
        ))),
    }
}

/// Largest system (grains, all silos) stepped with [`AUTO_LANES`] threads a grain (two kernels
/// a step) by default, in place of one kernel a step or one thread a grain. An NVIDIA H200,
/// 2026-12-24, best of three alternated on the same settled state (docs/performance.md): a lone
/// 4 000-grain silo 5.74 µs a step with 4 threads a grain against 6.57 with one kernel a step
/// and 7.02 with two kernels and one thread; 2 copies (8 000 grains) 6.03 against 7.00 (one
/// thread); 4 copies (16 000) 7.04 against 7.28; 8 copies (32 000) 11.70 against 8.42 — there
/// four threads a grain fill the card and lose.
pub(super) const LANES_UP_TO: usize = 16_384;
/// Threads a grain of a small system under SILO_CUDA_LANES=auto.
pub(super) const AUTO_LANES: u32 = 4;

/// Threads a grain of the force kernel (SILO_CUDA_LANES: 1, 2, 4, 8 or auto).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum LanesSetting {
    /// This many for every system (1, 2, 4 or 8).
    Fixed(u32),
    /// [`AUTO_LANES`] up to [`LANES_UP_TO`] grains, 1 above (the persistent kernel tries
    /// [`PERSIST_AUTO_LANES`] first: [`persist_lanes`]). The default.
    Auto,
}

impl LanesSetting {
    /// Threads a grain for an ensemble of `grains`.
    pub(super) fn lanes(self, grains: usize) -> u32 {
        match self {
            LanesSetting::Fixed(l) => l,
            LanesSetting::Auto if grains <= LANES_UP_TO => AUTO_LANES,
            LanesSetting::Auto => 1,
        }
    }
}

/// The setting used where SILO_CUDA_LANES is unset (the physics suite and silo_cuda's GPU tests
/// passed on it, 21/21 and 8/8, on an H200, 2026-12-24).
const LANES_DEFAULT: LanesSetting = LanesSetting::Auto;

/// Reads SILO_CUDA_LANES (None: unset).
pub(super) fn lanes_setting(v: Option<&str>) -> std::result::Result<LanesSetting, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(LANES_DEFAULT),
        Some("1") => Ok(LanesSetting::Fixed(1)),
        Some("2") => Ok(LanesSetting::Fixed(2)),
        Some("4") => Ok(LanesSetting::Fixed(4)),
        Some("8") => Ok(LanesSetting::Fixed(8)),
        Some("auto") => Ok(LanesSetting::Auto),
        Some(other) => Err(CudaError::Setting(format!(
            "SILO_CUDA_LANES={other}: use 1 (a thread a grain), 2, 4 or 8 (threads a grain, the list slots shared among them) or auto ({AUTO_LANES} up to {LANES_UP_TO} grains, 1 above)"
        ))),
    }
}

/// Largest system (grains, all silos) stepped by one kernel a step with several threads a grain
/// (`dem_step_fused_l2`/`_l4`) under SILO_CUDA_FUSED=auto. An NVIDIA H200, 2026-12-24, 4 threads
/// a grain, best of three alternated on the same settled state (spreads ≤ 0.3 %), one kernel a
/// step against two: 4 000 grains 5.071 against 5.722 µs a step, 8 000 5.357 against 6.012,
/// 16 000 6.141 against 7.056, kinetic energies equal to the last digit. Above it a grain has
/// one thread ([`LANES_UP_TO`]).
pub(super) const FUSED_LANES_UP_TO: usize = LANES_UP_TO;

/// Whether an ensemble of `grains` takes one kernel a step, under SILO_CUDA_FUSED's `fused`
/// and with `lanes` threads a grain: auto takes it up to [`FUSED_UP_TO`] grains with one thread
/// a grain and up to [`FUSED_LANES_UP_TO`] with several; 1 always (with `lanes` threads a
/// grain), 0 never.
pub(super) fn fused_wanted(fused: Switch, lanes: u32, grains: usize) -> bool {
    match fused {
        Switch::On => true,
        Switch::Off => false,
        Switch::Auto { .. } if lanes > 1 => grains <= FUSED_LANES_UP_TO,
        Switch::Auto { .. } | Switch::From { .. } => fused.wanted(grains),
    }
}

/// When an ensemble of a sweep drops the silos whose points have left it (SILO_CUDA_COMPACT; see
/// `CudaGroup`): a finished silo's threads still start at every launch and keep the grid at the
/// ensemble's first size (and its launch path, chosen by size), so the last points of a campaign
/// ran at the full ensemble's step time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Compaction {
    /// Never (0): the ensemble keeps its first layout to the end.
    Never,
    /// At the first advance after any point has left (1; for tests: every rebuild path taken).
    Always,
    /// Once the points that left hold at least [`COMPACT_SHARE`] of the grains the ensemble
    /// steps (auto, the default: [`COMPACT_DEFAULT`]).
    Auto,
}

/// The share of an ensemble's grains whose points have left at which `Compaction::Auto` rebuilds
/// it without them. Modelled on the 45-point campaign (issue 27m's finishing steps, the bare
/// step times of docs/performance.md by size, 30–100 ms a rebuild): 47.1 s of stepping without,
/// 42.2–42.7 s at a quarter (8 rebuilds), 42.3–45.4 s at every point's end (44).
pub(super) const COMPACT_SHARE: f64 = 0.25;

impl Compaction {
    /// Whether an ensemble stepping `stepped` grains, of which `left` belong to points that left,
    /// is rebuilt without them.
    pub(super) fn due(self, left: usize, stepped: usize) -> bool {
        left > 0
            && match self {
                Compaction::Never => false,
                Compaction::Always => true,
                Compaction::Auto => left as f64 >= COMPACT_SHARE * stepped as f64,
            }
    }
}

/// The setting used where SILO_CUDA_COMPACT is unset: auto. On an NVIDIA H100, 2026-12-24
/// (docs/performance.md, "eighth session"), auto passed the physics suite and the campaign's 316
/// tables came out byte-identical under 0, 1 and auto; the campaign's ensemble took 55.6 s under
/// auto against 57.8 s under 0 with the driver's compute cache warm, but 66.2 s on a fresh
/// machine, its observations waiting while the driver compiled the preloaded PTX; the preload
/// now loads CUBINs that NVRTC compiled on its own thread (run on a card: "ninth session").
pub(super) const COMPACT_DEFAULT: Compaction = Compaction::Auto;

/// Reads SILO_CUDA_COMPACT (None: unset, [`COMPACT_DEFAULT`]).
pub(super) fn compact_setting(v: Option<&str>) -> std::result::Result<Compaction, CudaError> {
    match v.map(str::trim) {
        None | Some("") => Ok(COMPACT_DEFAULT),
        Some("auto") => Ok(Compaction::Auto),
        Some("0") | Some("off") => Ok(Compaction::Never),
        Some("1") | Some("on") => Ok(Compaction::Always),
        Some(other) => Err(CudaError::Setting(format!(
            "SILO_CUDA_COMPACT={other}: use 0 (an ensemble keeps every silo to its end), 1 (rebuilt without the silos of the points that left, at the next advance) or auto (once they hold a quarter of its grains)"
        ))),
    }
}

/// Every tuning variable, read once (an error names the variable and its values) and then applied
/// to each size an ensemble takes: when it is built, and again when it is compacted.
#[derive(Debug, Clone, Copy)]
pub(super) struct Tuning {
    pub(super) block: u32,
    pub(super) coop_block: u32,
    pub(super) coop: Switch,
    pub(super) persist: Switch,
    /// SILO_CUDA_PERSIST_BLOCK where set (None: [`persist_block`]'s rule).
    pub(super) persist_block: Option<u32>,
    pub(super) persist_carry: bool,
    pub(super) persist_lazy: bool,
    pub(super) persist_vote: bool,
    pub(super) persist_defer: bool,
    pub(super) bin: BinSetting,
    pub(super) maxreg: MaxRegSetting,
    pub(super) gather: GatherSetting,
    pub(super) lanes: LanesSetting,
    pub(super) fused: Switch,
    pub(super) pdl: Switch,
    pub(super) hoist: Switch,
    pub(super) stride: Switch,
    pub(super) prefetch: Switch,
    pub(super) compact: Compaction,
    pub(super) observe_streams: usize,
    pub(super) packed_download: bool,
}

impl Tuning {
    /// The values of the SILO_CUDA_* variables of this process.
    pub(super) fn read() -> std::result::Result<Tuning, CudaError> {
        Ok(Tuning {
            block: block_setting(
                "SILO_CUDA_BLOCK",
                env("SILO_CUDA_BLOCK").as_deref(),
                super::BLOCK,
                &[32, 64, 128, 256, 512],
            )?,
            coop_block: block_setting(
                "SILO_CUDA_COOP_BLOCK",
                env("SILO_CUDA_COOP_BLOCK").as_deref(),
                COOP_BLOCK,
                &[32, 64, 128, 256],
            )?,
            coop: coop_setting(env("SILO_CUDA_COOP").as_deref())?,
            persist: persist_setting(env("SILO_CUDA_PERSIST").as_deref())?,
            // Unset: no threads a block of its own (persist_block's rule by threads a grain).
            persist_block: env("SILO_CUDA_PERSIST_BLOCK")
                .filter(|v| !v.trim().is_empty())
                .map(|v| {
                    block_setting(
                        "SILO_CUDA_PERSIST_BLOCK",
                        Some(&v),
                        0,
                        &[32, 64, 128, 256, 512],
                    )
                })
                .transpose()?,
            persist_carry: carry_setting(env("SILO_CUDA_PERSIST_CARRY").as_deref())?,
            persist_lazy: persist_bin_setting(env("SILO_CUDA_PERSIST_BIN").as_deref())?,
            persist_vote: persist_sync_setting(env("SILO_CUDA_PERSIST_SYNC").as_deref())?,
            persist_defer: persist_defer_setting(env("SILO_CUDA_PERSIST_DEFER").as_deref())?,
            bin: bin_setting(env("SILO_CUDA_BIN").as_deref())?,
            maxreg: maxreg_setting(env("SILO_CUDA_MAXREG").as_deref())?,
            gather: gather_setting(env("SILO_CUDA_GATHER").as_deref())?,
            lanes: lanes_setting(env("SILO_CUDA_LANES").as_deref())?,
            fused: fused_setting(env("SILO_CUDA_FUSED").as_deref())?,
            pdl: pdl_setting(env("SILO_CUDA_PDL").as_deref())?,
            hoist: hoist_setting(env("SILO_CUDA_HOIST").as_deref())?,
            stride: stride_setting(env("SILO_CUDA_STRIDE").as_deref())?,
            prefetch: prefetch_setting(env("SILO_CUDA_PREFETCH").as_deref())?,
            compact: compact_setting(env("SILO_CUDA_COMPACT").as_deref())?,
            observe_streams: observe_streams_setting(env("SILO_CUDA_OBSERVE_STREAMS").as_deref())?,
            packed_download: download_setting(env("SILO_CUDA_DOWNLOAD").as_deref())?,
        })
    }

    /// How the step kernels of an ensemble of `grains` (all silos) are compiled.
    pub(super) fn variant(&self, grains: usize) -> Variant {
        Variant {
            maxreg: self.maxreg.cap(grains),
            gather: self.gather.gather(grains),
            pdl: self.pdl.wanted(grains),
            hoist: self.hoist.wanted(grains),
            prefetch: self.prefetch.wanted(grains),
        }
    }
}

/// An environment variable's value, if it is set.
pub(super) fn env(name: &str) -> Option<String> {
    std::env::var(name).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_read_every_documented_value_and_reject_others() {
        assert_eq!(coop_setting(None).unwrap(), COOP_DEFAULT);
        assert_eq!(coop_setting(Some("0")).unwrap(), Switch::Off);
        assert_eq!(coop_setting(Some("on")).unwrap(), Switch::On);
        let coop_auto = coop_setting(Some(" auto ")).unwrap();
        assert_eq!(
            coop_auto,
            Switch::Auto {
                up_to: COOP_MAX_GRAINS
            }
        );
        let e = coop_setting(Some("yes")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_COOP=yes") && e.contains("auto"),
            "{e}"
        );
        assert_eq!(persist_setting(None).unwrap(), PERSIST_DEFAULT);
        assert_eq!(persist_setting(Some("1")).unwrap(), Switch::On);
        let persist_auto = persist_setting(Some("auto")).unwrap();
        assert!(persist_auto.wanted(PERSIST_UP_TO) && !persist_auto.wanted(PERSIST_UP_TO + 1));
        let e = persist_setting(Some("2")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_PERSIST=2") && e.contains("auto"),
            "{e}"
        );
        assert!(carry_setting(None).unwrap() && !carry_setting(Some("0")).unwrap());
        assert!(
            carry_setting(Some("yes"))
                .unwrap_err()
                .to_string()
                .contains("SILO_CUDA_PERSIST_CARRY=yes")
        );
        assert!(persist_bin_setting(None).unwrap() && !persist_bin_setting(Some("every")).unwrap());
        assert!(
            persist_bin_setting(Some("lazy"))
                .unwrap_err()
                .to_string()
                .contains("SILO_CUDA_PERSIST_BIN=lazy")
        );
        assert!(
            persist_sync_setting(None).unwrap() && !persist_sync_setting(Some("flag")).unwrap()
        );
        assert!(
            persist_sync_setting(Some("load"))
                .unwrap_err()
                .to_string()
                .contains("SILO_CUDA_PERSIST_SYNC=load")
        );
        assert!(persist_defer_setting(None).unwrap() && !persist_defer_setting(Some("0")).unwrap());
        assert!(
            persist_defer_setting(Some("later"))
                .unwrap_err()
                .to_string()
                .contains("SILO_CUDA_PERSIST_DEFER=later")
        );
        assert_eq!(fused_setting(None).unwrap(), FUSED_DEFAULT);
        assert_eq!(fused_setting(Some("1")).unwrap(), Switch::On);
        assert_eq!(fused_setting(Some(" off")).unwrap(), Switch::Off);
        let fused_auto = fused_setting(Some("auto")).unwrap();
        assert_eq!(fused_auto, Switch::Auto { up_to: FUSED_UP_TO });
        assert_eq!(FUSED_DEFAULT, fused_auto);
        assert_eq!(BIN_DEFAULT, BinSetting::Auto);
        assert_eq!(MAXREG_DEFAULT, MaxRegSetting::Auto);
        assert_eq!(GATHER_DEFAULT, GatherSetting::Auto);
        let e = fused_setting(Some("yes")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_FUSED=yes") && e.contains("auto"),
            "{e}"
        );
        assert!(fused_auto.wanted(FUSED_UP_TO) && !fused_auto.wanted(FUSED_UP_TO + 1));
        assert!(Switch::On.wanted(usize::MAX) && !Switch::Off.wanted(1));
        assert_eq!(bin_setting(Some("")).unwrap(), BIN_DEFAULT);
        assert_eq!(bin_setting(Some("due")).unwrap(), BinSetting::Due);
        assert_eq!(bin_setting(Some("every")).unwrap(), BinSetting::Every);
        assert!(bin_setting(Some("lazy")).is_err());
        assert!(coop_auto.wanted(COOP_MAX_GRAINS) && !coop_auto.wanted(COOP_MAX_GRAINS + 1));
        for read in [hoist_setting, pdl_setting] {
            assert_eq!(read(None).unwrap(), Switch::Auto { up_to: HOIST_UP_TO });
            assert_eq!(read(Some("on ")).unwrap(), Switch::On);
            assert_eq!(read(Some("0")).unwrap(), Switch::Off);
            let auto = read(Some("auto")).unwrap();
            assert!(auto.wanted(HOIST_UP_TO) && !auto.wanted(HOIST_UP_TO + 1));
        }
        let stride = stride_setting(None).unwrap();
        assert_eq!(stride, STRIDE_DEFAULT);
        assert!(!stride.wanted(96_000) && stride.wanted(STRIDE_FROM) && stride.wanted(1_024_000));
        assert_eq!(stride_setting(Some("auto")).unwrap(), STRIDE_DEFAULT);
        assert!(stride_setting(Some("1")).unwrap().wanted(1));
        assert!(!stride_setting(Some("off")).unwrap().wanted(10_000_000));
        assert!(stride_setting(Some("x")).is_err());
        let auto = prefetch_setting(None).unwrap();
        assert_eq!(auto, prefetch_setting(Some("auto")).unwrap());
        assert!(!auto.wanted(128_000) && auto.wanted(PREFETCH_FROM));
        assert!(!prefetch_setting(Some("0")).unwrap().wanted(10_000_000));
        assert!(prefetch_setting(Some(" 1")).unwrap().wanted(1));
        let e = prefetch_setting(Some("2")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_PREFETCH=2") && e.contains("use 0"),
            "{e}"
        );
        let e = hoist_setting(Some("2")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_HOIST=2") && e.contains("use 0"),
            "{e}"
        );
        let e = pdl_setting(Some("yes")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_PDL=yes") && e.contains("sm_90"),
            "{e}"
        );
        assert!(BinSetting::Auto.lazy(LARGE_ABOVE + 1) && !BinSetting::Auto.lazy(LARGE_ABOVE));
        assert!(BinSetting::Due.lazy(1) && !BinSetting::Every.lazy(usize::MAX));
        assert_eq!(maxreg_setting(None).unwrap(), MAXREG_DEFAULT);
        assert_eq!(maxreg_setting(Some("auto")).unwrap(), MaxRegSetting::Auto);
        assert_eq!(
            maxreg_setting(Some(" 80")).unwrap(),
            MaxRegSetting::Fixed(80)
        );
        assert_eq!(maxreg_setting(Some("0")).unwrap(), MaxRegSetting::Fixed(0));
        assert_eq!(MaxRegSetting::Auto.cap(LARGE_ABOVE), 0);
        assert_eq!(MaxRegSetting::Auto.cap(LARGE_ABOVE + 1), LARGE_MAXREG);
        assert_eq!(MaxRegSetting::Fixed(96).cap(1), 96);
        assert_eq!(gather_setting(None).unwrap(), GATHER_DEFAULT);
        assert_eq!(gather_setting(Some("auto")).unwrap(), GatherSetting::Auto);
        assert_eq!(
            gather_setting(Some("scalar")).unwrap(),
            GatherSetting::Fixed(Gather::Scalar)
        );
        assert_eq!(
            gather_setting(Some(" ahead")).unwrap(),
            GatherSetting::Fixed(Gather::Ahead)
        );
        let e = gather_setting(Some("fast")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_GATHER=fast") && e.contains("ahead"),
            "{e}"
        );
        assert_eq!(GatherSetting::Auto.gather(AHEAD_UP_TO), Gather::Ahead);
        assert_eq!(GatherSetting::Auto.gather(AHEAD_UP_TO + 1), Gather::Scalar);
        assert_eq!(GatherSetting::Auto.gather(LARGE_ABOVE), Gather::Scalar);
        assert_eq!(GatherSetting::Auto.gather(LARGE_ABOVE + 1), Gather::Vector);
        assert_eq!(
            GatherSetting::Fixed(Gather::Vector).gather(1),
            Gather::Vector
        );
        assert_eq!(lanes_setting(None).unwrap(), LANES_DEFAULT);
        assert_eq!(LANES_DEFAULT, LanesSetting::Auto);
        assert_eq!(lanes_setting(Some("4")).unwrap(), LanesSetting::Fixed(4));
        assert_eq!(lanes_setting(Some("8")).unwrap(), LanesSetting::Fixed(8));
        // The persistent kernel: 32 grains a block unless set; eight threads a grain tried first
        // under auto lanes where it would step the system, else only the lanes chosen.
        assert_eq!(persist_block(None, 2), 64);
        assert_eq!(persist_block(None, 4), 128);
        assert_eq!(persist_block(None, 8), 256);
        assert_eq!(persist_block(Some(128), 8), 128);
        let auto = Switch::Auto {
            up_to: PERSIST_UP_TO,
        };
        assert_eq!(persist_lanes(LanesSetting::Auto, auto, 4000, 4), vec![8, 4]);
        assert_eq!(
            persist_lanes(LanesSetting::Auto, auto, PERSIST_UP_TO + 1, 4),
            vec![4]
        );
        assert_eq!(
            persist_lanes(LanesSetting::Auto, Switch::Off, 4000, 4),
            vec![4]
        );
        assert_eq!(
            persist_lanes(LanesSetting::Auto, Switch::On, 100_000, 4),
            vec![8, 4]
        );
        assert_eq!(
            persist_lanes(LanesSetting::Fixed(4), auto, 4000, 4),
            vec![4]
        );
        assert_eq!(
            persist_lanes(LanesSetting::Fixed(2), Switch::On, 4000, 2),
            vec![2]
        );
        assert_eq!(persist_lanes(LanesSetting::Auto, auto, 4000, 1), vec![1]);
        assert!(
            lanes_setting(Some("16"))
                .unwrap_err()
                .to_string()
                .contains("SILO_CUDA_LANES=16")
        );
        assert_eq!(lanes_setting(Some(" 1")).unwrap(), LanesSetting::Fixed(1));
        assert_eq!(lanes_setting(Some("auto")).unwrap(), LanesSetting::Auto);
        assert_eq!(LanesSetting::Auto.lanes(4000), AUTO_LANES);
        assert_eq!(LanesSetting::Auto.lanes(LANES_UP_TO + 1), 1);
        assert_eq!(LanesSetting::Fixed(2).lanes(1_000_000), 2);
        // Small systems: one kernel a step, with several threads a grain up to their bound.
        assert!(fused_wanted(fused_auto, AUTO_LANES, 4000));
        assert!(fused_wanted(fused_auto, AUTO_LANES, FUSED_LANES_UP_TO));
        assert!(!fused_wanted(fused_auto, 2, FUSED_LANES_UP_TO + 1));
        assert!(fused_wanted(fused_auto, 1, 4000));
        assert!(fused_wanted(Switch::On, AUTO_LANES, 4000));
        assert!(!fused_wanted(fused_auto, 1, FUSED_UP_TO + 1));
        assert!(!fused_wanted(Switch::Off, 1, 4000));
        let e = lanes_setting(Some("3")).unwrap_err().to_string();
        assert!(e.contains("SILO_CUDA_LANES=3"), "{e}");
        for bad in ["81", "24", "256", "many"] {
            let e = maxreg_setting(Some(bad)).unwrap_err().to_string();
            assert!(e.contains(&format!("SILO_CUDA_MAXREG={bad}")), "{e}");
        }
        assert_eq!(compact_setting(None).unwrap(), COMPACT_DEFAULT);
        assert_eq!(compact_setting(Some("auto")).unwrap(), Compaction::Auto);
        assert_eq!(compact_setting(Some(" 1")).unwrap(), Compaction::Always);
        assert_eq!(compact_setting(Some("off")).unwrap(), Compaction::Never);
        let e = compact_setting(Some("yes")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_COMPACT=yes") && e.contains("auto"),
            "{e}"
        );
        // Nothing left: never; a quarter of the stepped grains left: auto compacts.
        assert!(!Compaction::Always.due(0, 100));
        assert!(Compaction::Always.due(1, 100) && !Compaction::Never.due(100, 100));
        assert!(Compaction::Auto.due(25, 100) && !Compaction::Auto.due(24, 100));
        assert_eq!(
            observe_streams_setting(None).unwrap(),
            OBSERVE_STREAMS_DEFAULT
        );
        assert_eq!(observe_streams_setting(Some(" 1 ")).unwrap(), 1);
        assert_eq!(observe_streams_setting(Some("32")).unwrap(), 32);
        for bad in ["0", "33", "-1", "eight"] {
            let e = observe_streams_setting(Some(bad)).unwrap_err().to_string();
            assert!(
                e.contains(&format!("SILO_CUDA_OBSERVE_STREAMS={bad}")) && e.contains("32"),
                "{e}"
            );
        }
        assert_eq!(download_setting(None).unwrap(), PACKED_DOWNLOAD_DEFAULT);
        assert!(download_setting(Some(" packed")).unwrap());
        assert!(!download_setting(Some("planes")).unwrap());
        let e = download_setting(Some("fast")).unwrap_err().to_string();
        assert!(
            e.contains("SILO_CUDA_DOWNLOAD=fast") && e.contains("packed"),
            "{e}"
        );
        assert_eq!(block_setting("B", None, 64, &[32, 64]).unwrap(), 64);
        assert_eq!(block_setting("B", Some("32"), 64, &[32, 64]).unwrap(), 32);
        let e = block_setting("SILO_CUDA_BLOCK", Some("100"), 64, &[32, 64])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("SILO_CUDA_BLOCK=100") && e.contains("[32, 64]"),
            "{e}"
        );
    }
}
