//! Many independent silos in one set of device arrays, stepped by one CUDA graph.

use crate::kernels::compile_ptx;
use cudarc::driver::{
    CudaContext, CudaFunction, CudaGraph, CudaSlice, CudaStream, DeviceRepr, LaunchConfig,
    PushKernelArg, sys,
};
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
const BLOCK: u32 = 128;
const NO_ERROR: i32 = i32::MAX;
/// Cell capacity (`CELL_CAP` in dem.cu, passed to NVRTC by kernels.rs).
pub(crate) const CELL_CAP: usize = 8;
/// Branch cuts one contact may have in obs_stress (`MAX_CUTS` in measure.cu, passed to NVRTC by
/// kernels.rs).
pub(crate) const MAX_CUTS: usize = 64;

/// The captured step graph, movable to another thread.
struct SendGraph(CudaGraph);

// SAFETY: CUDA graph objects may be used from any thread as long as calls on one graph are
// serialized (CUDA driver API, "Graph object thread safety"). The graph lives inside its
// CudaEnsemble and is only touched through `&mut CudaEnsemble` (launch) or its drop, so calls
// are serialized by Rust's borrow rules; an ensemble shared by the points of a sweep sits
// behind a Mutex (silo_dem::group::Lockstep). cudarc binds the context to the calling
// thread before each launch.
unsafe impl Send for SendGraph {}

/// A silo's wall contacts on the GPU (obs_walls' output).
struct WallList {
    wall: CudaSlice<i32>,
    pos: CudaSlice<f64>,
    normal: CudaSlice<f64>,
    tangential: CudaSlice<f64>,
    count: CudaSlice<i32>,
}

/// Per-silo constants, laid out as `struct Silo` in dem.cu.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct SiloParams {
    width: f64,
    base_z0: f64,
    base_v: f64,
    gravity: f64,
    k_n: f64,
    k_s: f64,
    gamma_n: f64,
    gamma_s: f64,
    mu: f64,
    mu_w: f64,
    cell_w: f64,
    cell_h: f64,
    z_lo: f64,
    skin: f64,
    half_skin2: f64,
    base_step0: i64,
    nx: i32,
    nz: i32,
    cell0: i32,
    grain0: i32,
    count: i32,
    /// 1 while the silo is stepped; 0 once it left its ensemble.
    active: i32,
}

// SAFETY: SiloParams is #[repr(C)], Copy, made of plain numbers, and matches `struct Silo` in
// dem.cu field for field (f64 ×15, i64, i32 ×6: 152 bytes, 8-byte aligned; asserted here and,
// against the size passed as -DSILO_PARAMS_SIZE, by a static_assert in dem.cu).
unsafe impl DeviceRepr for SiloParams {}
const _: () = assert!(size_of::<SiloParams>() == 152 && align_of::<SiloParams>() == 8);

/// Enough blocks of `block` threads for `threads` threads (at least one block).
fn grid(threads: usize, block: u32) -> LaunchConfig {
    LaunchConfig {
        grid_dim: ((threads as u32).div_ceil(block).max(1), 1, 1),
        block_dim: (block, 1, 1),
        shared_mem_bytes: 0,
    }
}

fn gpu_err(e: impl std::fmt::Debug) -> DemError {
    DemError::Backend {
        backend: "cuda",
        message: format!("{e:?}"),
    }
}

struct Kernels {
    step: CudaFunction,
    bin: CudaFunction,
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
    cell_count: [CudaSlice<i32>; 2],
    cell_items: [CudaSlice<i32>; 2],
    total_cells: usize,
    flags: [CudaSlice<i32>; 2],
    errors: CudaSlice<i32>,
    counter: CudaSlice<i64>,
    slot_force: CudaSlice<f64>,
    wall_force: CudaSlice<f64>,
    sums: CudaSlice<f64>,
    parity: usize,
    step: u64,
    /// Per silo: whether the recorded forces are not those of its current state (after an
    /// upload or a base-velocity change, until its next step or observation).
    stale: Vec<bool>,
    /// `dem_reduce`'s per-silo sums of the current recorded forces (one reduction serves
    /// every silo's observation of a batch); cleared whenever the state or the base changes.
    sums_cache: Option<Vec<f64>>,
    graph: Option<SendGraph>,
    /// Threads per block of the per-grain kernels (SILO_CUDA_BLOCK overrides, for tuning).
    block: u32,
}

impl CudaEnsemble {
    /// Uploads one snapshot per silo (all at the same step, with the same dt) to GPU 0.
    pub fn new(models: &[Model], snapshots: &[Snapshot]) -> Result<CudaEnsemble> {
        crate::device_available().map_err(|m| DemError::Backend {
            backend: "cuda",
            message: m,
        })?;
        if models.is_empty() || models.len() != snapshots.len() {
            return Err(DemError::StateMismatch(
                "an ensemble needs one model per snapshot".into(),
            ));
        }
        let dt = models[0].dt;
        let step = snapshots[0].step;
        for (m, s) in models.iter().zip(snapshots) {
            if m.dt != dt || s.step != step {
                return Err(DemError::StateMismatch(
                    "all silos of an ensemble must share dt and the step count".into(),
                ));
            }
            s.grains.validate().map_err(DemError::StateMismatch)?;
            // The same checks as the CPU backend's upload.
            let g = &s.grains;
            for i in 0..g.len() {
                if !(g.radius[i] > 0.0 && g.mass[i] > 0.0 && g.inertia[i] > 0.0) {
                    return Err(DemError::StateMismatch(format!(
                        "grain {i} has a non-positive radius, mass or inertia"
                    )));
                }
                if g.radius[i].is_nan() || g.radius[i] > m.radius_max * (1.0 + 1e-12) {
                    return Err(DemError::StateMismatch(format!(
                        "grain {i} has radius {} cm, above the model's maximum {} cm",
                        g.radius[i], m.radius_max
                    )));
                }
            }
        }
        let ctx = CudaContext::new(0).map_err(gpu_err)?;
        // SAFETY: one stream does all the work, so cudarc's cross-stream event tracking is not
        // needed; it must be off for stream capture (CRATES.md).
        unsafe { ctx.disable_event_tracking() };
        let stream = ctx.new_stream().map_err(gpu_err)?;
        let (major, minor) = ctx.compute_capability().map_err(gpu_err)?;
        let ptx =
            compile_ptx("compute_90").or_else(|_| compile_ptx(&format!("compute_{major}{minor}")));
        let ptx = ptx.map_err(|m| DemError::Backend {
            backend: "cuda",
            message: m,
        })?;
        let module = ctx
            .load_module(cudarc::nvrtc::Ptx::from_src(ptx))
            .map_err(gpu_err)?;
        let f = |name: &str| module.load_function(name).map_err(gpu_err);
        let k = Kernels {
            step: f("dem_step")?,
            bin: f("dem_bin")?,
            build: f("dem_build")?,
            counter: f("dem_counter")?,
            pack: f("dem_pack")?,
            record: f("dem_record")?,
            reduce: f("dem_reduce")?,
            stress: f("obs_stress")?,
            walls: f("obs_walls")?,
            profile: f("obs_profile")?,
            psi6_grain: f("obs_psi6_grain")?,
            psi6_sum: f("obs_psi6_sum")?,
        };
        let device = format!("{} (sm_{major}{minor})", ctx.name().map_err(gpu_err)?);

        // Host-side layout of all silos.
        let n: usize = snapshots.iter().map(|s| s.grains.len()).sum();
        let mut params = Vec::new();
        let mut silo_of = Vec::with_capacity(n);
        let mut cells = 0usize;
        let mut grain0 = 0usize;
        for (si, (m, s)) in models.iter().zip(snapshots).enumerate() {
            let g = &s.grains;
            let cell = 2.0 * m.radius_max + m.skin;
            let nx = ((m.width / cell).floor() as usize).max(1);
            let base_z = s.base.height(s.step, dt);
            let z_min = g.z.iter().cloned().fold(base_z, f64::min);
            let z_max = g.z.iter().cloned().fold(base_z, f64::max);
            let z_lo = z_min - 4.0 * cell;
            let nz = ((z_max - z_lo) / cell).ceil() as usize
                + 8
                + ((z_max - z_min) / cell * 0.1) as usize;
            params.push(SiloParams {
                width: m.width,
                base_z0: s.base.z0,
                base_v: s.base.velocity,
                gravity: m.gravity,
                k_n: m.law.k_n,
                k_s: m.law.k_s,
                gamma_n: m.law.gamma_n,
                gamma_s: m.law.gamma_s,
                mu: m.mu,
                mu_w: m.mu_w,
                cell_w: m.width / nx as f64,
                cell_h: cell,
                z_lo,
                skin: m.skin,
                half_skin2: 0.25 * m.skin * m.skin,
                base_step0: s.base.step0 as i64,
                nx: nx as i32,
                nz: nz as i32,
                cell0: cells as i32,
                grain0: grain0 as i32,
                count: g.len() as i32,
                active: 1,
            });
            cells += nx * nz;
            silo_of.extend(std::iter::repeat_n(si as i32, g.len()));
            grain0 += g.len();
        }
        let cat = |f: &dyn Fn(&GrainState) -> Vec<f64>| -> Vec<f64> {
            snapshots.iter().flat_map(|s| f(&s.grains)).collect()
        };
        let pos = cat(&|g| g.x.iter().zip(&g.z).flat_map(|(x, z)| [*x, *z]).collect());
        let vel = cat(&|g| {
            (0..g.len())
                .flat_map(|i| [g.vx[i], g.vz[i], g.omega[i]])
                .collect()
        });
        let acc = cat(&|g| {
            (0..g.len())
                .flat_map(|i| [g.ax[i], g.az[i], g.alpha[i]])
                .collect()
        });
        let radius = cat(&|g| g.radius.clone());
        let mass = cat(&|g| g.mass.clone());
        let inertia = cat(&|g| g.inertia.clone());
        let theta = cat(&|g| g.theta.clone());
        // The predictor of the first step (mirrors silo_dem::cpu::CpuBackend::predict_all).
        let mut pred = vec![0.0; 6 * n];
        // Between steps the current centres live in the predictor buffer the last step read:
        // pred[1] at parity 0.
        let mut cur = vec![0.0; 6 * n];
        for i in 0..n {
            cur[6 * i] = pos[2 * i];
            cur[6 * i + 1] = pos[2 * i + 1];
            cur[6 * i + 5] = radius[i];
            let (x, z) = (pos[2 * i], pos[2 * i + 1]);
            let (v, a) = (&vel[3 * i..3 * i + 3], &acc[3 * i..3 * i + 3]);
            pred[6 * i] = x + v[0] * dt + 0.5 * a[0] * dt * dt;
            pred[6 * i + 1] = z + v[1] * dt + 0.5 * a[1] * dt * dt;
            pred[6 * i + 2] = v[0] + a[0] * dt;
            pred[6 * i + 3] = v[1] + a[1] * dt;
            pred[6 * i + 4] = v[2] + a[2] * dt;
            pred[6 * i + 5] = radius[i];
        }
        let st = &stream;
        let up = |v: &[f64]| st.clone_htod(v).map_err(gpu_err);
        let zeros_f = |len: usize| st.alloc_zeros::<f64>(len).map_err(gpu_err);
        let zeros_i = |len: usize| st.alloc_zeros::<i32>(len).map_err(gpu_err);
        let inv = |v: &[f64]| v.iter().map(|x| 1.0 / x).collect::<Vec<_>>();
        let mut e = CudaEnsemble {
            d_params: st.clone_htod(&params).map_err(gpu_err)?,
            silo_of: st.clone_htod(&silo_of).map_err(gpu_err)?,
            pred: [up(&pred)?, up(&cur)?],
            scratch: zeros_f(6 * n)?,
            vel: up(&vel)?,
            acc: up(&acc)?,
            theta: up(&theta)?,
            inv_mass: up(&inv(&mass))?,
            inv_inertia: up(&inv(&inertia))?,
            mass: up(&mass)?,
            inertia: up(&inertia)?,
            ref_pos: zeros_f(2 * n)?,
            ids: st.alloc_zeros::<u32>(SLOTS * n).map_err(gpu_err)?,
            len: st.alloc_zeros::<u32>(n).map_err(gpu_err)?,
            zeta: zeros_f(SLOTS * n)?,
            wall_zeta: zeros_f(3 * n)?,
            cell_count: [zeros_i(cells)?, zeros_i(cells)?],
            cell_items: [zeros_i(cells * CELL_CAP)?, zeros_i(cells * CELL_CAP)?],
            total_cells: cells,
            flags: [st.clone_htod(&[1i32]).map_err(gpu_err)?, zeros_i(1)?],
            errors: st
                .clone_htod(&[NO_ERROR, NO_ERROR, NO_ERROR, NO_ERROR, 0, NO_ERROR])
                .map_err(gpu_err)?,
            counter: st.clone_htod(&[step as i64]).map_err(gpu_err)?,
            slot_force: zeros_f(2 * SLOTS * n)?,
            wall_force: zeros_f(6 * n)?,
            sums: zeros_f(8 * params.len())?,
            ctx: ctx.clone(),
            stream: stream.clone(),
            k,
            device,
            n,
            dt,
            models: models.to_vec(),
            bases: snapshots.iter().map(|s| s.base).collect(),
            params,
            parity: 0,
            step,
            stale: vec![true; snapshots.len()],
            sums_cache: None,
            graph: None,
            block: std::env::var("SILO_CUDA_BLOCK")
                .ok()
                .and_then(|b| b.parse().ok())
                .filter(|b| [32, 64, 128, 256, 512].contains(b))
                .unwrap_or(BLOCK),
        };
        // Bin and build the lists at the predicted centres, then place the history.
        e.launch_bin()?;
        e.launch_build(-1)?;
        e.check_errors()?;
        e.load_history(snapshots)?;
        Ok(e)
    }

    /// The buffer holding the current centres and radii: the predictor the last step read.
    fn current(&self) -> &CudaSlice<f64> {
        &self.pred[1 - self.parity]
    }

    fn cfg(&self) -> LaunchConfig {
        grid(self.n, self.block)
    }

    fn launch_bin(&mut self) -> Result<()> {
        let n = self.n as i32;
        let p = self.parity;
        let mut b = self.stream.launch_builder(&self.k.bin);
        b.arg(&n)
            .arg(&self.d_params)
            .arg(&self.silo_of)
            .arg(&self.pred[p]);
        b.arg(&self.cell_count[p])
            .arg(&self.cell_items[p])
            .arg(&self.errors);
        // SAFETY: argument list matches dem_bin's signature; all buffers hold n grains.
        unsafe { b.launch(self.cfg()) }.map_err(gpu_err)?;
        Ok(())
    }

    /// Launches dem_build for the predictor buffer of the current parity.
    fn launch_build(&mut self, k_in_batch: i32) -> Result<()> {
        let n = self.n as i32;
        let p = self.parity;
        let q = 1 - p;
        let cells = self.total_cells as i32;
        let dt = self.dt;
        let mut b = self.stream.launch_builder(&self.k.build);
        b.arg(&n)
            .arg(&self.d_params)
            .arg(&self.silo_of)
            .arg(&self.counter)
            .arg(&k_in_batch)
            .arg(&dt);
        b.arg(&self.pred[p])
            .arg(&self.cell_count[p])
            .arg(&self.cell_items[p])
            .arg(&self.cell_count[q])
            .arg(&cells);
        b.arg(&self.flags[p])
            .arg(&self.flags[q])
            .arg(&self.ids)
            .arg(&self.len)
            .arg(&self.zeta)
            .arg(&self.ref_pos);
        b.arg(&self.errors);
        // SAFETY: argument list matches dem_build's signature; sizes as allocated in `new`.
        unsafe { b.launch(self.cfg()) }.map_err(gpu_err)?;
        Ok(())
    }

    /// Launches one step (dem_step then dem_build) at offset `k` within a batch.
    fn launch_step(&mut self, k_in_batch: i32, record: bool) -> Result<()> {
        let n = self.n as i32;
        let p = self.parity;
        let q = 1 - p;
        let dt = self.dt;
        let rec = record as i32;
        {
            let mut b = self.stream.launch_builder(&self.k.step);
            b.arg(&n)
                .arg(&self.d_params)
                .arg(&self.silo_of)
                .arg(&self.counter)
                .arg(&k_in_batch)
                .arg(&dt);
            b.arg(&self.pred[p])
                .arg(&self.pred[q])
                .arg(&self.vel)
                .arg(&self.acc)
                .arg(&self.theta);
            b.arg(&self.inv_mass)
                .arg(&self.inv_inertia)
                .arg(&self.ref_pos)
                .arg(&self.ids)
                .arg(&self.len);
            b.arg(&self.zeta)
                .arg(&self.wall_zeta)
                .arg(&self.cell_count[q])
                .arg(&self.cell_items[q]);
            b.arg(&self.flags[q])
                .arg(&self.errors)
                .arg(&rec)
                .arg(&self.slot_force)
                .arg(&self.wall_force);
            // SAFETY: argument list matches dem_step's signature; sizes as allocated in `new`.
            unsafe { b.launch(self.cfg()) }.map_err(gpu_err)?;
        }
        self.parity = q;
        self.launch_build(k_in_batch)
    }

    fn launch_counter(&mut self, add: i64) -> Result<()> {
        let mut b = self.stream.launch_builder(&self.k.counter);
        b.arg(&self.counter).arg(&add);
        let cfg = grid(1, 1);
        // SAFETY: dem_counter(long long*, long long).
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(())
    }

    fn capture_graph(&mut self) -> Result<()> {
        self.stream
            .begin_capture(sys::CUstreamCaptureMode::CU_STREAM_CAPTURE_MODE_THREAD_LOCAL)
            .map_err(gpu_err)?;
        let mut res = Ok(());
        for k in 0..GRAPH_STEPS {
            res = res.and_then(|_| self.launch_step(k as i32, k + 1 == GRAPH_STEPS));
        }
        res = res.and_then(|_| self.launch_counter(GRAPH_STEPS as i64));
        let graph = self
            .stream
            .end_capture(sys::CUgraphInstantiate_flags(0))
            .map_err(gpu_err)?;
        res?;
        self.graph =
            Some(SendGraph(graph.ok_or_else(|| {
                gpu_err("stream capture produced no graph")
            })?));
        Ok(())
    }

    /// Number of silos.
    pub fn silos(&self) -> usize {
        self.params.len()
    }

    /// GPU name.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Steps taken.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Advances every silo by `steps` steps: whole batches replay the CUDA graph, the rest
    /// is launched directly; the last step records contact forces for observation.
    pub fn advance(&mut self, steps: u64) -> Result<()> {
        self.advance_steps(steps)?;
        self.check_errors()
    }

    fn advance_steps(&mut self, steps: u64) -> Result<()> {
        let mut left = steps;
        while left > 0 {
            if self.parity == 0 && left >= GRAPH_STEPS as u64 {
                if self.graph.is_none() {
                    self.capture_graph()?;
                }
                self.graph
                    .as_ref()
                    .expect("captured")
                    .0
                    .launch()
                    .map_err(gpu_err)?;
                left -= GRAPH_STEPS as u64;
                self.step += GRAPH_STEPS as u64;
            } else {
                self.launch_step(0, left == 1)?;
                self.launch_counter(1)?;
                left -= 1;
                self.step += 1;
            }
        }
        if steps > 0 {
            // The last step recorded the forces of every active silo.
            for (st, p) in self.stale.iter_mut().zip(&self.params) {
                *st = p.active == 0;
            }
            self.sums_cache = None;
        }
        Ok(())
    }

    fn check_errors(&mut self) -> Result<()> {
        match self.take_error()? {
            Some((_, e)) => Err(e),
            None => Ok(()),
        }
    }

    /// Reads the error slots; the first error found (with its silo) is returned and the slots
    /// are cleared, so that the other silos can go on.
    fn take_error(&mut self) -> Result<Option<(usize, DemError)>> {
        let e = self.stream.clone_dtoh(&self.errors).map_err(gpu_err)?;
        let step = e[4] as u64;
        let mut found = None;
        if e[0] != NO_ERROR {
            found = Some((
                e[0],
                DemError::NonFinite {
                    step,
                    grain: self.local(e[0]),
                    what: "a non-finite force or position".into(),
                },
            ));
        } else if e[3] != NO_ERROR {
            // Where the grain is now (it was caught at `step`, the batch went on).
            let g = e[3].max(0) as usize;
            let at = if g < self.n {
                self.stream
                    .clone_dtoh(&self.current().slice(6 * g..6 * g + 2))
                    .unwrap_or_else(|_| vec![f64::NAN; 2])
            } else {
                vec![f64::NAN; 2]
            };
            found = Some((
                e[3],
                DemError::Escaped {
                    step,
                    grain: self.local(e[3]),
                    x: at[0],
                    z: at[1],
                },
            ));
        } else if e[1] != NO_ERROR {
            found = Some((
                e[1],
                DemError::NeighborOverflow {
                    step,
                    grain: self.local(e[1]),
                    count: SLOTS + 1,
                    max: SLOTS,
                },
            ));
        } else if e[5] != NO_ERROR {
            let silo = self.silo_of(e[5]);
            found = Some((
                e[5],
                DemError::TooFast {
                    step,
                    grain: self.local(e[5]),
                    skin: self.models[silo].skin,
                },
            ));
        } else if e[2] != NO_ERROR {
            found = Some((
                e[2],
                DemError::Backend {
                    backend: "cuda",
                    message: format!(
                        "more than {CELL_CAP} grains in one neighbour cell near grain {} (grains overlap far too much)",
                        self.local(e[2])
                    ),
                },
            ));
        }
        let Some((g, err)) = found else {
            return Ok(None);
        };
        self.stream
            .memcpy_htod(
                &[NO_ERROR, NO_ERROR, NO_ERROR, NO_ERROR, 0, NO_ERROR],
                &mut self.errors,
            )
            .map_err(gpu_err)?;
        Ok(Some((self.silo_of(g), err)))
    }

    /// The silo of a global grain index.
    fn silo_of(&self, g: i32) -> usize {
        let g = g.max(0) as usize;
        self.params
            .iter()
            .rposition(|p| p.grain0 as usize <= g)
            .unwrap_or(0)
    }

    /// Advances every active silo by `steps`; a silo whose grains failed is switched off and
    /// returned with its error, the others go on.
    pub fn advance_group(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>> {
        self.advance_steps(steps)?;
        // One error slot per kind: a second silo failing in the same batch shows at its
        // next step (its state stays non-finite, escaped or overlapping).
        let mut failed = Vec::new();
        if let Some((silo, e)) = self.take_error()? {
            self.deactivate(silo)?;
            failed.push((silo, e));
        }
        Ok(failed)
    }

    /// Stops stepping a silo (it finished, or failed); it is never stepped again.
    pub fn deactivate(&mut self, silo: usize) -> Result<()> {
        if self.params[silo].active == 0 {
            return Ok(());
        }
        self.params[silo].active = 0;
        self.stream
            .memcpy_htod(&self.params, &mut self.d_params)
            .map_err(gpu_err)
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

    /// Sets a silo's base velocity from the current step on.
    pub fn set_base_velocity(&mut self, silo: usize, velocity: f64) -> Result<()> {
        if !velocity.is_finite() {
            return Err(DemError::InvalidParameter {
                name: "base velocity",
                value: velocity,
                reason: "must be finite".into(),
            });
        }
        let b = &mut self.bases[silo];
        *b = BaseMotion {
            z0: b.height(self.step, self.dt),
            velocity,
            step0: self.step,
        };
        let p = &mut self.params[silo];
        p.base_z0 = b.z0;
        p.base_v = velocity;
        p.base_step0 = self.step as i64;
        self.stream
            .memcpy_htod(&self.params, &mut self.d_params)
            .map_err(gpu_err)?;
        self.stale[silo] = true;
        self.sums_cache = None;
        Ok(())
    }

    /// A silo's base motion.
    pub fn base(&self, silo: usize) -> BaseMotion {
        self.bases[silo]
    }

    fn load_history(&mut self, snapshots: &[Snapshot]) -> Result<()> {
        let n = self.n;
        let ids = self.stream.clone_dtoh(&self.ids).map_err(gpu_err)?;
        let len = self.stream.clone_dtoh(&self.len).map_err(gpu_err)?;
        let mut zeta = vec![0.0; SLOTS * n];
        let mut wall = vec![0.0; 3 * n];
        for (si, s) in snapshots.iter().enumerate() {
            let g0 = self.params[si].grain0 as usize;
            let count = s.grains.len();
            let mut put = |i: usize, j: usize, z: f64| -> bool {
                let (gi, gj) = (g0 + i, (g0 + j) as u32);
                match (0..len[gi] as usize).find(|&k| ids[k * n + gi] == gj) {
                    Some(k) => {
                        zeta[k * n + gi] = z;
                        true
                    }
                    None => false,
                }
            };
            for &(i, j, z) in &s.history.pairs {
                let (i, j) = (i as usize, j as usize);
                if i >= count || j >= count || !put(i, j, z) || !put(j, i, z) {
                    return Err(DemError::StateMismatch(format!(
                        "contact history names the pair ({i}, {j}), which is not in contact"
                    )));
                }
            }
            for &(i, w, z) in &s.history.walls {
                if i as usize >= count || w > 2 {
                    return Err(DemError::StateMismatch(format!(
                        "wall history names grain {i}, wall {w}"
                    )));
                }
                wall[w as usize * n + g0 + i as usize] = z;
            }
        }
        self.stream
            .memcpy_htod(&zeta, &mut self.zeta)
            .map_err(gpu_err)?;
        self.stream
            .memcpy_htod(&wall, &mut self.wall_zeta)
            .map_err(gpu_err)?;
        Ok(())
    }

    /// Downloads one silo's full state.
    pub fn download(&self, silo: usize) -> Result<Snapshot> {
        let st = &self.stream;
        let d = |s: &CudaSlice<f64>| st.clone_dtoh(s).map_err(gpu_err);
        let cur = d(self.current())?;
        let (vel, acc, theta) = (d(&self.vel)?, d(&self.acc)?, d(&self.theta)?);
        let (mass, inertia) = (d(&self.mass)?, d(&self.inertia)?);
        let (zeta, wall) = (d(&self.zeta)?, d(&self.wall_zeta)?);
        let ids = st.clone_dtoh(&self.ids).map_err(gpu_err)?;
        let len = st.clone_dtoh(&self.len).map_err(gpu_err)?;
        let n = self.n;
        let r = self.range(silo);
        let g0 = r.start;
        let mut g = GrainState::default();
        let mut h = ContactHistory::default();
        for i in r.clone() {
            g.x.push(cur[6 * i]);
            g.z.push(cur[6 * i + 1]);
            g.theta.push(theta[i]);
            g.vx.push(vel[3 * i]);
            g.vz.push(vel[3 * i + 1]);
            g.omega.push(vel[3 * i + 2]);
            g.ax.push(acc[3 * i]);
            g.az.push(acc[3 * i + 1]);
            g.alpha.push(acc[3 * i + 2]);
            g.radius.push(cur[6 * i + 5]);
            g.mass.push(mass[i]);
            g.inertia.push(inertia[i]);
            for k in 0..len[i] as usize {
                let j = ids[k * n + i] as usize;
                let z = zeta[k * n + i];
                if i < j && z != 0.0 {
                    h.pairs.push(((i - g0) as u32, (j - g0) as u32, z));
                }
            }
            for w in 0..3 {
                let z = wall[w * n + i];
                if z != 0.0 {
                    h.walls.push(((i - g0) as u32, w as u8, z));
                }
            }
        }
        Ok(Snapshot {
            step: self.step,
            time: self.step as f64 * self.dt,
            base: self.bases[silo],
            grains: g,
            history: h,
        })
    }

    /// Records the contact forces of a silo's current state if the last step did not (after
    /// an upload, or a change of its base velocity). Only that silo's grains are re-evaluated:
    /// the others keep the forces their last step recorded, as they would alone.
    fn ensure_recorded(&mut self, silo: usize) -> Result<()> {
        if !self.stale[silo] {
            return Ok(());
        }
        let r = self.range(silo);
        let (n, g0, m) = (self.n as i32, r.start as i32, r.len() as i32);
        let dt = self.dt;
        let cfg = grid(m as usize, self.block);
        {
            let mut b = self.stream.launch_builder(&self.k.pack);
            b.arg(&g0)
                .arg(&m)
                .arg(self.current())
                .arg(&self.vel)
                .arg(&self.scratch);
            // SAFETY: dem_pack(int, int, const double*, const double*, double*); grains
            // g0 .. g0+m exist.
            unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        }
        let mut b = self.stream.launch_builder(&self.k.record);
        b.arg(&n)
            .arg(&g0)
            .arg(&m)
            .arg(&self.d_params)
            .arg(&self.silo_of)
            .arg(&self.counter)
            .arg(&dt)
            .arg(&self.scratch);
        b.arg(&self.ids)
            .arg(&self.len)
            .arg(&self.zeta)
            .arg(&self.wall_zeta)
            .arg(&self.slot_force)
            .arg(&self.wall_force);
        // SAFETY: argument list matches dem_record's signature; its partners are in the same
        // silo, whose grains dem_pack just packed.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        self.stale[silo] = false;
        self.sums_cache = None;
        Ok(())
    }

    /// Observes one silo. Everything is computed on the GPU from the recorded contact forces:
    /// wall forces, kinetic energy and column height (`dem_reduce`), the stress field, the wall
    /// contacts and profile, and ψ6 (`measure.cu`); the host copies only the results. The stress
    /// field, wall profile and wall contacts are bitwise those of silo-dem's functions on the
    /// same forces; ψ6 agrees to rounding (CUDA's atan2 and sincos are not glibc's). Only the
    /// full contact list (`req.contacts`), and stress cells finer than R_max/15, are assembled
    /// on the host from copied records ([`CudaEnsemble::observe_host`]).
    pub fn observe(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation> {
        let fine = req.stress.is_some_and(|(nc, _)| {
            let h = self.models[silo].width / nc.max(1) as f64;
            4.0 + 4.0 * self.models[silo].radius_max / h > (MAX_CUTS - 4) as f64
        });
        if req.contacts || fine || self.range(silo).is_empty() {
            return self.observe_host(silo, req);
        }
        let mut o = self.observe_scalars(silo)?;
        if let Some((nc, assignment)) = req.stress {
            o.stress = Some(self.stress_on_gpu(silo, &o, nc.max(1), assignment)?);
        }
        if req.wall_profile.is_some() || req.wall_contacts {
            let list = self.wall_list(silo, o.base_z)?;
            if let Some(bin) = req.wall_profile {
                o.wall_profile = Some(self.profile_on_gpu(&list, o.column_height, bin)?);
            }
            if req.wall_contacts {
                o.wall_contacts = Some(self.download_wall_list(&list)?);
            }
        }
        if req.psi6 {
            o.psi6 = Some(self.psi6_on_gpu(silo)?);
        }
        Ok(o)
    }

    /// The scalars of an observation (forces, energy, height), reduced on the GPU.
    fn observe_scalars(&mut self, silo: usize) -> Result<Observation> {
        self.ensure_recorded(silo)?;
        let base_z = self.bases[silo].height(self.step, self.dt);
        let sums = self.reduce()?;
        let s = &sums[8 * silo..8 * silo + 8];
        Ok(Observation {
            step: self.step,
            time: self.step as f64 * self.dt,
            base_z,
            walls: WallForces {
                left_normal: s[0],
                left_tangential: s[1],
                right_normal: s[2],
                right_tangential: s[3],
                base_normal: s[4],
                base_tangential: s[5],
            },
            kinetic_energy: s[6],
            column_height: (s[7] - base_z).max(0.0),
            stress: None,
            wall_profile: None,
            wall_contacts: None,
            psi6: None,
            contacts: None,
        })
    }

    fn stress_on_gpu(
        &mut self,
        silo: usize,
        o: &Observation,
        nc: usize,
        assignment: StressAssignment,
    ) -> Result<StressField> {
        let width = self.models[silo].width;
        let h = width / nc as f64;
        let rows = ((o.column_height / h).ceil() as usize).max(1);
        let cells = nc * rows;
        let out = self.stream.alloc_zeros::<f64>(4 * cells).map_err(gpu_err)?;
        let r = self.range(silo);
        let (g0, m, n) = (r.start as i32, r.len() as i32, self.n as i32);
        let (nc_i, rows_i) = (nc as i32, rows as i32);
        let branch = matches!(assignment, StressAssignment::Branch) as i32;
        let reach = 2.0 * self.models[silo].radius_max;
        let mut b = self.stream.launch_builder(&self.k.stress);
        b.arg(&g0).arg(&m).arg(&n).arg(self.current());
        b.arg(&self.ids)
            .arg(&self.len)
            .arg(&self.slot_force)
            .arg(&self.wall_force);
        b.arg(&width).arg(&o.base_z).arg(&h).arg(&nc_i).arg(&rows_i);
        b.arg(&branch).arg(&reach).arg(&out);
        let cfg = LaunchConfig {
            grid_dim: (rows as u32, 1, 1),
            block_dim: (256, 1, 1),
            shared_mem_bytes: 0,
        };
        // SAFETY: argument list matches obs_stress's signature; `out` holds 4 × cells, one
        // block per row, 256 threads (a multiple of 32, ≤ the kernel's 1024-entry list).
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        let v = self.stream.clone_dtoh(&out).map_err(gpu_err)?;
        Ok(StressField {
            cells_across: nc,
            rows,
            cell: h,
            base_z: o.base_z,
            sxx: v[..cells].to_vec(),
            sxz: v[cells..2 * cells].to_vec(),
            szx: v[2 * cells..3 * cells].to_vec(),
            szz: v[3 * cells..].to_vec(),
        })
    }

    /// The silo's wall contacts, compacted on the GPU in (grain, wall) order.
    fn wall_list(&mut self, silo: usize, base_z: f64) -> Result<WallList> {
        let r = self.range(silo);
        let cap = 3 * r.len();
        let st = &self.stream;
        let l = WallList {
            wall: st.alloc_zeros::<i32>(cap).map_err(gpu_err)?,
            pos: st.alloc_zeros::<f64>(cap).map_err(gpu_err)?,
            normal: st.alloc_zeros::<f64>(cap).map_err(gpu_err)?,
            tangential: st.alloc_zeros::<f64>(cap).map_err(gpu_err)?,
            count: st.alloc_zeros::<i32>(1).map_err(gpu_err)?,
        };
        let (g0, m, n) = (r.start as i32, r.len() as i32, self.n as i32);
        let mut b = self.stream.launch_builder(&self.k.walls);
        b.arg(&g0).arg(&m).arg(&n).arg(self.current());
        b.arg(&self.wall_force).arg(&base_z);
        b.arg(&l.wall)
            .arg(&l.pos)
            .arg(&l.normal)
            .arg(&l.tangential)
            .arg(&l.count);
        let cfg = grid(1024, 1024);
        // SAFETY: argument list matches obs_walls's signature; the lists hold 3m entries.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(l)
    }

    fn download_wall_list(&self, l: &WallList) -> Result<Vec<WallContact>> {
        let st = &self.stream;
        let count = st.clone_dtoh(&l.count).map_err(gpu_err)?[0] as usize;
        if count == 0 {
            return Ok(Vec::new());
        }
        let wall = st.clone_dtoh(&l.wall.slice(..count)).map_err(gpu_err)?;
        let pos = st.clone_dtoh(&l.pos.slice(..count)).map_err(gpu_err)?;
        let normal = st.clone_dtoh(&l.normal.slice(..count)).map_err(gpu_err)?;
        let tangential = st
            .clone_dtoh(&l.tangential.slice(..count))
            .map_err(gpu_err)?;
        Ok((0..count)
            .map(|k| WallContact {
                wall: wall[k] as u8,
                position: pos[k],
                normal: normal[k],
                tangential: tangential[k],
            })
            .collect())
    }

    fn profile_on_gpu(&mut self, l: &WallList, height: f64, bin: f64) -> Result<WallProfile> {
        let nb = ((height / bin).ceil() as usize).max(1);
        let out = self.stream.alloc_zeros::<f64>(4 * nb).map_err(gpu_err)?;
        let nb_i = nb as i32;
        let mut b = self.stream.launch_builder(&self.k.profile);
        b.arg(&l.count)
            .arg(&l.wall)
            .arg(&l.pos)
            .arg(&l.normal)
            .arg(&l.tangential);
        b.arg(&bin).arg(&nb_i).arg(&out);
        let cfg = grid(nb, 128);
        // SAFETY: argument list matches obs_profile's signature; `out` holds 4 × nb.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        let v = self.stream.clone_dtoh(&out).map_err(gpu_err)?;
        Ok(WallProfile {
            bin,
            left_normal: v[..nb].to_vec(),
            left_tangential: v[nb..2 * nb].to_vec(),
            right_normal: v[2 * nb..3 * nb].to_vec(),
            right_tangential: v[3 * nb..].to_vec(),
        })
    }

    fn psi6_on_gpu(&mut self, silo: usize) -> Result<Psi6> {
        let r = self.range(silo);
        let (g0, m, n) = (r.start as i32, r.len() as i32, self.n as i32);
        let part = self
            .stream
            .alloc_zeros::<f64>(5 * r.len())
            .map_err(gpu_err)?;
        let out = self.stream.alloc_zeros::<f64>(5).map_err(gpu_err)?;
        let mut b = self.stream.launch_builder(&self.k.psi6_grain);
        b.arg(&g0).arg(&m).arg(&n).arg(self.current());
        b.arg(&self.ids)
            .arg(&self.len)
            .arg(&self.slot_force)
            .arg(&part);
        let cfg = grid(m as usize, 128);
        // SAFETY: argument list matches obs_psi6_grain's signature; `part` holds 5m.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        let mut b = self.stream.launch_builder(&self.k.psi6_sum);
        b.arg(&m).arg(&part).arg(&out);
        let cfg = grid(256, 256);
        // SAFETY: obs_psi6_sum(int, const double*, double*), one block of 256.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        let v = self.stream.clone_dtoh(&out).map_err(gpu_err)?;
        let count = v[2] as usize;
        Ok(Psi6 {
            global: if count > 0 {
                v[0].hypot(v[1]) / count as f64
            } else {
                0.0
            },
            local: if v[4] > 0.0 { v[3] / v[4] } else { 0.0 },
            contacts: count,
        })
    }

    /// Observes one silo from its contact records copied to the host and silo-dem's
    /// functions (the reference the GPU reductions are tested against; also used for the full
    /// contact list).
    pub fn observe_host(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation> {
        let scalars = self.observe_scalars(silo)?;
        let base_z = scalars.base_z;
        let st = &self.stream;
        let n = self.n;
        let r = self.range(silo);
        let g0 = r.start;
        let cur = st.clone_dtoh(self.current()).map_err(gpu_err)?;
        let ids_all = st.clone_dtoh(&self.ids).map_err(gpu_err)?;
        let len_all = st.clone_dtoh(&self.len).map_err(gpu_err)?;
        let sf_all = st.clone_dtoh(&self.slot_force).map_err(gpu_err)?;
        let wf_all = st.clone_dtoh(&self.wall_force).map_err(gpu_err)?;
        let m = r.len();
        let mut pos = Vec::with_capacity(m);
        let mut radius = Vec::with_capacity(m);
        let mut ids = vec![0u32; m * SLOTS];
        let mut len = vec![0u32; m];
        let mut sf = vec![[0.0; 2]; m * SLOTS];
        let mut wf = vec![[ContactForce::default(); 3]; m];
        for (li, i) in r.clone().enumerate() {
            pos.push([cur[6 * i], cur[6 * i + 1]]);
            radius.push(cur[6 * i + 5]);
            len[li] = len_all[i];
            for k in 0..len_all[i] as usize {
                ids[li * SLOTS + k] = ids_all[k * n + i] - g0 as u32;
                sf[li * SLOTS + k] = [sf_all[2 * (k * n + i)], sf_all[2 * (k * n + i) + 1]];
            }
            for w in 0..3 {
                wf[li][w] = ContactForce {
                    f_n: wf_all[2 * (w * n + i)],
                    f_s: wf_all[2 * (w * n + i) + 1],
                };
            }
        }
        let frame = ContactFrame {
            width: self.models[silo].width,
            base_z,
            pos: &pos,
            radius: &radius,
            ids: &ids,
            len: &len,
            slot_force: &sf,
            wall_force: &wf,
        };
        let mut o = Observation::compute(
            &frame,
            req,
            scalars.step,
            scalars.time,
            scalars.kinetic_energy,
        );
        // The GPU's sums of the same forces (bitwise equal except for summation order).
        o.walls = scalars.walls;
        Ok(o)
    }

    fn reduce(&mut self) -> Result<Vec<f64>> {
        if let Some(s) = &self.sums_cache {
            return Ok(s.clone());
        }
        let ns = self.params.len() as i32;
        let n = self.n as i32;
        let mut b = self.stream.launch_builder(&self.k.reduce);
        b.arg(&ns)
            .arg(&self.d_params)
            .arg(&n)
            .arg(&self.wall_force)
            .arg(self.current())
            .arg(&self.vel);
        b.arg(&self.mass).arg(&self.inertia).arg(&self.sums);
        let cfg = LaunchConfig {
            grid_dim: (ns as u32, 1, 1),
            block_dim: (256, 1, 1),
            shared_mem_bytes: 0,
        };
        // SAFETY: argument list matches dem_reduce's signature; one block of 256 per silo.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        let sums = self.stream.clone_dtoh(&self.sums).map_err(gpu_err)?;
        self.sums_cache = Some(sums.clone());
        Ok(sums)
    }

    /// Waits for all queued work (for timing).
    pub fn synchronize(&self) -> Result<()> {
        self.stream.synchronize().map_err(gpu_err)
    }

    /// Number of cells in all grids (diagnostics).
    pub fn cells(&self) -> usize {
        let _ = &self.ctx;
        self.total_cells
    }
}

impl silo_dem::Group for CudaEnsemble {
    fn name(&self) -> &'static str {
        "cuda"
    }
    fn device(&self) -> String {
        self.device.clone()
    }
    fn silos(&self) -> usize {
        self.params.len()
    }
    fn grains(&self, silo: usize) -> usize {
        self.range(silo).len()
    }
    fn dt(&self) -> f64 {
        self.dt
    }
    fn step(&self) -> u64 {
        self.step
    }
    fn advance(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>> {
        self.advance_group(steps)
    }
    fn deactivate(&mut self, silo: usize) -> Result<()> {
        CudaEnsemble::deactivate(self, silo)
    }
    fn observe(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation> {
        CudaEnsemble::observe(self, silo, req)
    }
    fn download(&self, silo: usize) -> Result<Snapshot> {
        CudaEnsemble::download(self, silo)
    }
    fn base(&self, silo: usize) -> BaseMotion {
        self.bases[silo]
    }
    fn set_base_velocity(&mut self, silo: usize, velocity: f64) -> Result<()> {
        CudaEnsemble::set_base_velocity(self, silo, velocity)
    }
}

/// The CUDA backend for one silo: an ensemble of one.
pub struct CudaBackend {
    e: CudaEnsemble,
    model: Model,
}

impl CudaBackend {
    /// A backend holding `snapshot` on GPU 0. Fails cleanly without a driver or device.
    pub fn new(model: Model, snapshot: &Snapshot) -> Result<CudaBackend> {
        Ok(CudaBackend {
            e: CudaEnsemble::new(&[model], std::slice::from_ref(snapshot))?,
            model,
        })
    }

    /// The ensemble of one underneath (for its host-side reference measurements).
    pub fn ensemble_mut(&mut self) -> &mut CudaEnsemble {
        &mut self.e
    }
}

impl Backend for CudaBackend {
    fn name(&self) -> &'static str {
        "cuda"
    }
    fn device(&self) -> String {
        self.e.device.clone()
    }
    fn grains(&self) -> usize {
        self.e.n
    }
    fn step(&self) -> u64 {
        self.e.step
    }
    fn time(&self) -> f64 {
        self.e.step as f64 * self.model.dt
    }
    fn base(&self) -> BaseMotion {
        self.e.bases[0]
    }
    fn set_base_velocity(&mut self, velocity: f64) -> Result<()> {
        self.e.set_base_velocity(0, velocity)
    }
    fn advance(&mut self, steps: u64) -> Result<()> {
        self.e.advance(steps)
    }
    fn observe(&mut self, req: &ObserveRequest) -> Result<Observation> {
        self.e.observe(0, req)
    }
    fn download(&self) -> Result<Snapshot> {
        self.e.download(0)
    }
    fn upload(&mut self, snapshot: &Snapshot) -> Result<()> {
        self.e = CudaEnsemble::new(&[self.model], std::slice::from_ref(snapshot))?;
        Ok(())
    }
}
