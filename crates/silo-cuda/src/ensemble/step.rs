//! Stepping: the kernels of one step, the captured CUDA graph, batches, error records, base
//! motion and switching silos off.

use super::*;
use cudarc::driver::{DevicePtr, LaunchArgs};

/// A kernel's argument list as it is built, in the kernel's order: cudarc's launch builder
/// (plain launches) or [`RawArgs`] (programmatic dependent launches, which the builder cannot
/// make). The step kernels' lists are written once, against this, for both.
pub(super) trait KernelArgs<'a> {
    /// A device buffer.
    fn buf<T>(&mut self, s: &'a CudaSlice<T>) -> &mut Self;
    /// A scalar (int, long long or double).
    fn val<T: Scalar>(&mut self, v: &'a T) -> &mut Self;
}

/// A kernel scalar as an 8-byte cell of a raw argument list (little-endian: an int's bytes
/// start its cell, as the driver reads them).
pub(super) trait Scalar: cudarc::driver::DeviceRepr {
    fn cell(&self) -> u64;
}
impl Scalar for i32 {
    fn cell(&self) -> u64 {
        *self as u32 as u64
    }
}
impl Scalar for i64 {
    fn cell(&self) -> u64 {
        *self as u64
    }
}
impl Scalar for f64 {
    fn cell(&self) -> u64 {
        self.to_bits()
    }
}

impl<'a> KernelArgs<'a> for LaunchArgs<'a> {
    fn buf<T>(&mut self, s: &'a CudaSlice<T>) -> &mut Self {
        self.arg(s)
    }
    fn val<T: Scalar>(&mut self, v: &'a T) -> &mut Self {
        self.arg(v)
    }
}

/// A raw argument list for `cuLaunchKernelEx`: each argument's value in an 8-byte cell
/// (device pointers, ints, long longs and doubles all fit).
pub(super) struct RawArgs<'a> {
    stream: &'a CudaStream,
    cells: Vec<u64>,
}

impl<'a> KernelArgs<'a> for RawArgs<'a> {
    fn buf<T>(&mut self, s: &'a CudaSlice<T>) -> &mut Self {
        self.cells.push(s.device_ptr(self.stream).0);
        self
    }
    fn val<T: Scalar>(&mut self, v: &'a T) -> &mut Self {
        self.cells.push(v.cell());
        self
    }
}

impl<'a> RawArgs<'a> {
    pub(super) fn new(stream: &'a CudaStream) -> Self {
        RawArgs {
            stream,
            cells: Vec::with_capacity(40),
        }
    }

    /// Launches `f` on `cfg` as a programmatic dependent launch
    /// (CU_LAUNCH_ATTRIBUTE_PROGRAMMATIC_STREAM_SERIALIZATION): it may start while the stream's
    /// previous kernel runs, so `f` must wait for it itself (the step kernels compiled with
    /// STEP_PDL do, at their top).
    ///
    /// # Safety
    /// The cells must be `f`'s parameters, in order, with buffers large enough for it.
    pub(super) unsafe fn launch_pdl(mut self, f: &CudaFunction, cfg: LaunchConfig) -> Result<()> {
        let mut params: Vec<*mut std::ffi::c_void> = self
            .cells
            .iter_mut()
            .map(|c| c as *mut u64 as *mut std::ffi::c_void)
            .collect();
        // SAFETY: the attribute union is plain data; the field set is the one the id names.
        let mut attr: sys::CUlaunchAttribute = unsafe { std::mem::zeroed() };
        attr.id = sys::CUlaunchAttributeID::CU_LAUNCH_ATTRIBUTE_PROGRAMMATIC_STREAM_SERIALIZATION;
        attr.value.programmaticStreamSerializationAllowed = 1;
        let config = sys::CUlaunchConfig {
            gridDimX: cfg.grid_dim.0,
            gridDimY: cfg.grid_dim.1,
            gridDimZ: cfg.grid_dim.2,
            blockDimX: cfg.block_dim.0,
            blockDimY: cfg.block_dim.1,
            blockDimZ: cfg.block_dim.2,
            sharedMemBytes: cfg.shared_mem_bytes,
            hStream: self.stream.cu_stream(),
            attrs: &mut attr,
            numAttrs: 1,
        };
        // SAFETY: `params` points at one live cell per parameter (the caller's promise), and
        // `self.cells` and `attr` outlive the call, which copies what they hold.
        unsafe {
            sys::cuLaunchKernelEx(
                &config,
                f.cu_function(),
                params.as_mut_ptr(),
                std::ptr::null_mut(),
            )
        }
        .result()
        .map_err(gpu_err)
    }
}

/// Launches kernel `$f` on `$cfg` of ensemble `$e`, its arguments pushed by `$e.$push(args,
/// …)`: as a programmatic dependent launch where SILO_CUDA_PDL compiled the step kernels for it
/// (`Variant::pdl`), else through cudarc's builder. Unsafe as a kernel launch is: `$push` must
/// push `$f`'s parameters in order, with buffers large enough for `$cfg`.
macro_rules! launch_step_kernel {
    ($e:expr, $f:expr, $cfg:expr, $push:ident ( $($arg:expr),* )) => {{
        if $e.variant.pdl {
            let mut a = RawArgs::new(&$e.stream);
            $e.$push(&mut a, $($arg),*);
            a.launch_pdl($f, $cfg)
        } else {
            let mut b = $e.stream.launch_builder($f);
            $e.$push(&mut b, $($arg),*);
            b.launch($cfg).map(|_| ()).map_err(gpu_err)
        }
    }};
}

impl CudaEnsemble {
    /// The buffer holding the current centres and radii: the predictor the last step read.
    pub(super) fn current(&self) -> &CudaSlice<f64> {
        &self.pred[1 - self.parity]
    }

    pub(super) fn cfg(&self) -> LaunchConfig {
        grid(self.n, self.block)
    }

    pub(super) fn launch_bin(&mut self) -> Result<()> {
        let n = self.n as i32;
        let p = self.parity;
        let mut b = self.stream.launch_builder(&self.k.bin);
        b.arg(&n)
            .arg(&self.d_params)
            .arg(&self.silo_of)
            .arg(&self.counter)
            .arg(&self.pred[p]);
        b.arg(&self.cell_count[p])
            .arg(&self.cell_items[p])
            .arg(&self.errors);
        // SAFETY: argument list matches dem_bin's signature; all buffers hold n grains.
        unsafe { b.launch(self.cfg()) }.map_err(gpu_err)?;
        Ok(())
    }

    /// Pushes the scalars and per-silo arrays dem_build, dem_step (and its lanes variants) and
    /// dem_step_fused take first: grains, silo constants, silo of each grain, the step counter,
    /// the offset within the batch, dt.
    fn push_step_head<'a, A: KernelArgs<'a>>(
        &'a self,
        b: &mut A,
        n: &'a i32,
        k_in_batch: &'a i32,
        dt: &'a f64,
    ) {
        b.val(n)
            .buf(&self.d_params)
            .buf(&self.silo_of)
            .buf(&self.counter)
            .val(k_in_batch)
            .val(dt);
    }

    /// Pushes the per-grain arrays every step kernel takes after its scalars, in their order:
    /// predictor in (current parity) and out, velocities, accelerations, θ, inverse masses and
    /// inertias, reference positions, then the lists and histories (ids, len, ζ, wall ζ).
    fn push_grain_arrays<'a, A: KernelArgs<'a>>(&'a self, b: &mut A) {
        let p = self.parity;
        b.buf(&self.pred[p])
            .buf(&self.pred[1 - p])
            .buf(&self.vel)
            .buf(&self.acc)
            .buf(&self.theta)
            .buf(&self.inv_mass)
            .buf(&self.inv_inertia)
            .buf(&self.ref_pos);
        b.buf(&self.ids)
            .buf(&self.len)
            .buf(&self.zeta)
            .buf(&self.wall_zeta);
    }

    /// Launches dem_build for the predictor buffer of the current parity: rebuilds the lists
    /// from its cells if its flag is set, and clears the other grid and flag, which the next
    /// dem_step bins into. `k_in_batch` + 1 is the offset of the step after which the rebuild
    /// happens (-1: the counter's own step).
    pub(super) fn launch_build(&mut self, k_in_batch: i32) -> Result<()> {
        let n = self.n as i32;
        let cells = self.total_cells as i32;
        let dt = self.dt;
        // SAFETY: build_args pushes dem_build's signature; sizes as allocated in `new`.
        unsafe {
            launch_step_kernel!(
                self,
                &self.k.build,
                self.flagged_cfg,
                build_args(&n, &k_in_batch, &dt, &cells)
            )
        }
    }

    /// dem_build's arguments (`launch_build`).
    fn build_args<'a, A: KernelArgs<'a>>(
        &'a self,
        b: &mut A,
        n: &'a i32,
        k_in_batch: &'a i32,
        dt: &'a f64,
        cells: &'a i32,
    ) {
        let p = self.parity;
        let q = 1 - p;
        self.push_step_head(b, n, k_in_batch, dt);
        b.buf(&self.pred[p])
            .buf(&self.cell_count[p])
            .buf(&self.cell_items[p])
            .buf(&self.cell_count[q])
            .val(cells);
        b.buf(&self.flags[p])
            .buf(&self.flags[q])
            .buf(&self.ids)
            .buf(&self.len)
            .buf(&self.zeta)
            .buf(&self.ref_pos);
        b.buf(&self.errors);
    }

    /// Launches one step at offset `k` within a batch: dem_build (the rebuild the previous step
    /// flagged, if any), then dem_step. The rebuild comes at the start of the step rather than
    /// at the end of the one that flagged it, as on the CPU (silo_dem::cpu::CpuBackend::step_once),
    /// so that between advances the lists are those the last step used and recorded its contact
    /// forces with: observations pair every recorded force with its own partner.
    pub(super) fn launch_step(&mut self, k_in_batch: i32, record: bool) -> Result<()> {
        // The rebuild after the last completed step, counter + k.
        self.launch_build(k_in_batch - 1)?;
        let n = self.n as i32;
        let q = 1 - self.parity;
        let dt = self.dt;
        let rec = record as i32;
        let bin = (!self.lazy_bin) as i32;
        let (f, cfg) = match self.lanes {
            2 => (&self.k.step_l2, grid(2 * self.n, self.block)),
            4 => (&self.k.step_l4, grid(4 * self.n, self.block)),
            8 => (&self.k.step_l8, grid(8 * self.n, self.block)),
            _ => (&self.k.step, self.cfg()),
        };
        // SAFETY: step_args pushes dem_step's signature (dem_step_l2 and _l4 have the same);
        // sizes as allocated in `new`; LANES × n threads for the lanes kernels.
        unsafe { launch_step_kernel!(self, f, cfg, step_args(&n, &k_in_batch, &dt, &rec, &bin)) }?;
        if self.lazy_bin {
            // SAFETY: bin_due_args pushes dem_bin_due's signature; sizes as allocated in `new`.
            unsafe {
                launch_step_kernel!(
                    self,
                    &self.k.bin_due,
                    self.flagged_cfg,
                    bin_due_args(&n, &k_in_batch)
                )
            }?;
        }
        self.parity = q;
        Ok(())
    }

    /// dem_step's arguments (`launch_step`; dem_step_l2 and _l4 take the same).
    fn step_args<'a, A: KernelArgs<'a>>(
        &'a self,
        b: &mut A,
        n: &'a i32,
        k_in_batch: &'a i32,
        dt: &'a f64,
        rec: &'a i32,
        bin: &'a i32,
    ) {
        let q = 1 - self.parity;
        self.push_step_head(b, n, k_in_batch, dt);
        self.push_grain_arrays(b);
        b.buf(&self.cell_count[q]).buf(&self.cell_items[q]);
        b.buf(&self.flags[q])
            .buf(&self.errors)
            .val(rec)
            .val(bin)
            .buf(&self.slot_force)
            .buf(&self.wall_force);
    }

    /// dem_bin_due's arguments (`launch_step`, lazy binning), before the parity flips.
    fn bin_due_args<'a, A: KernelArgs<'a>>(&'a self, b: &mut A, n: &'a i32, k_in_batch: &'a i32) {
        let q = 1 - self.parity;
        b.val(n)
            .buf(&self.d_params)
            .buf(&self.silo_of)
            .buf(&self.counter)
            .val(k_in_batch)
            .buf(&self.pred[q])
            .buf(&self.flags[q])
            .buf(&self.cell_count[q])
            .buf(&self.cell_items[q])
            .buf(&self.errors);
    }

    /// Launches `steps` steps (≤ [`COOP_STEPS`]) of the cooperative kernel and moves the grids
    /// and the parity to where the per-step kernels look; false (nothing launched) where the
    /// driver finds the grid too large to be resident at once.
    pub(super) fn launch_coop(&mut self, cfg: LaunchConfig, steps: u64) -> Result<bool> {
        // The kernel's first step bins into grid 1 (slot 1 − parity), which a per-step launch
        // leaves as its rebuild read it: clear it (and its flag) first.
        let q0 = 1 - self.parity;
        self.stream
            .memset_zeros(&mut self.cell_count[q0])
            .map_err(gpu_err)?;
        self.stream
            .memset_zeros(&mut self.flags[q0])
            .map_err(gpu_err)?;
        let n = self.n as i32;
        let steps_i = steps as i32;
        let p = self.parity;
        let q = 1 - p;
        let cells = self.total_cells as i32;
        let dt = self.dt;
        let mut b = self.stream.launch_builder(&self.k.coop);
        b.arg(&n)
            .arg(&steps_i)
            .arg(&self.d_params)
            .arg(&self.silo_of)
            .arg(&self.counter)
            .arg(&dt);
        self.push_grain_arrays(&mut b);
        b.arg(&self.cell_count[p])
            .arg(&self.cell_items[p])
            .arg(&self.cell_count[q])
            .arg(&self.cell_items[q])
            .arg(&self.cell_count[2])
            .arg(&self.cell_items[2])
            .arg(&cells);
        b.arg(&self.flags[p])
            .arg(&self.flags[q])
            .arg(&self.flags[2])
            .arg(&self.barrier)
            .arg(&self.errors)
            .arg(&self.slot_force)
            .arg(&self.wall_force);
        // SAFETY: argument list matches dem_steps_coop's signature; sizes as allocated in
        // `new`; `cfg` has one thread per grain in blocks that fit on the GPU at once
        // (coop_config checked the occupancy), as the kernel's grid barrier requires.
        match unsafe { b.launch_cooperative(cfg) } {
            Ok(_) => {
                // The launch left the rebuild its last step flagged pending in grid steps % 3:
                // rename the three grids (and flags) to the per-step kernels' places.
                let (from, parity) = coop_renaming(p, steps);
                if from != [0, 1, 2] {
                    rename(&mut self.cell_count, from);
                    rename(&mut self.cell_items, from);
                    rename(&mut self.flags, from);
                    // The captured graphs hold the old buffers.
                    self.graphs = [None, None, None];
                }
                self.parity = parity;
                Ok(true)
            }
            Err(e) if e.0 == sys::CUresult::CUDA_ERROR_COOPERATIVE_LAUNCH_TOO_LARGE => Ok(false),
            Err(e) => Err(gpu_err(e)),
        }
    }

    /// Launches `steps` steps (≤ [`COOP_STEPS`]) of the persistent kernel (`dem_steps_persist_l2`
    /// or `_l4`), as `steps` launches of the fused kernel from grid `rot` would step them; false
    /// (nothing launched) where the driver finds the grid too large to be resident at once. The
    /// last step records the contact forces.
    pub(super) fn launch_persist(&mut self, cfg: LaunchConfig, steps: u64) -> Result<bool> {
        // The kernel's barrier counts arrivals from zero over the launch.
        self.stream
            .memset_zeros(&mut self.barrier)
            .map_err(gpu_err)?;
        let n = self.n as i32;
        let steps_i = steps as i32;
        let (g, gn, gc) = fused_grids(self.rot);
        let cells = self.total_cells as i32;
        let dt = self.dt;
        let rec = 1i32;
        let f = self
            .persist_kernel()
            .expect("persist_config chose a kernel for these lanes");
        let mut b = self.stream.launch_builder(f);
        b.arg(&n)
            .arg(&steps_i)
            .arg(&self.d_params)
            .arg(&self.silo_of)
            .arg(&self.counter)
            .arg(&dt);
        // pred_a (read by the first step) = pred[parity], pred_b, the other grain arrays.
        self.push_grain_arrays(&mut b);
        for q in [g, gn, gc] {
            b.arg(&self.cell_count[q])
                .arg(&self.cell_items[q])
                .arg(&self.flags[q]);
        }
        b.arg(&cells)
            .arg(&self.barrier)
            .arg(&self.errors)
            .arg(&rec)
            .arg(&self.slot_force)
            .arg(&self.wall_force);
        // SAFETY: the argument list matches dem_steps_persist_l2/_l4's signature; sizes as
        // allocated in `new`; the three grids are distinct buffers; `cfg` has `lanes` threads a
        // grain in blocks that all fit on the GPU at once (persist_config checked the
        // occupancy), as the kernel's grid barrier requires.
        match unsafe { b.launch_cooperative(cfg) } {
            Ok(_) => {
                self.parity ^= (steps & 1) as usize;
                self.rot = (self.rot + steps as usize) % 3;
                Ok(true)
            }
            Err(e) if e.0 == sys::CUresult::CUDA_ERROR_COOPERATIVE_LAUNCH_TOO_LARGE => Ok(false),
            Err(e) => Err(gpu_err(e)),
        }
    }

    /// Launches one step of the fused kernel (`dem_step_fused`, or `_l2`/`_l4`/`_l8` with 2, 4 or 8
    /// threads a grain) at offset `k` within a batch: the rebuild the
    /// previous step flagged (grid `rot`) and the step, binning into grid rot + 1 and clearing
    /// grid rot + 2 (mod 3), which the previous step's rebuild read.
    pub(super) fn launch_fused(&mut self, k_in_batch: i32, record: bool) -> Result<()> {
        let n = self.n as i32;
        let q = 1 - self.parity;
        let (g, gn, gc) = fused_grids(self.rot);
        let cells = self.total_cells as i32;
        let dt = self.dt;
        let rec = record as i32;
        let (f, cfg) = match self.lanes {
            2 => (&self.k.step_fused_l2, grid(2 * self.n, self.block)),
            4 => (&self.k.step_fused_l4, grid(4 * self.n, self.block)),
            8 => (&self.k.step_fused_l8, grid(8 * self.n, self.block)),
            _ => (&self.k.step_fused, self.cfg()),
        };
        // SAFETY: fused_args pushes dem_step_fused's signature (dem_step_fused_l2 and _l4 have
        // the same); sizes as allocated in `new`; the three grids are distinct buffers; LANES × n
        // threads for the lanes kernels.
        unsafe {
            launch_step_kernel!(
                self,
                f,
                cfg,
                fused_args(&n, &k_in_batch, &dt, (g, gn, gc), &cells, &rec)
            )
        }?;
        self.parity = q;
        self.rot = gn;
        Ok(())
    }

    /// dem_step_fused's arguments (`launch_fused`; `_l2` and `_l4` take the same): the head,
    /// the grain arrays, grids g (rebuilt from), gn (binned into) and gc (cleared), and the rest.
    #[allow(clippy::too_many_arguments)]
    fn fused_args<'a, A: KernelArgs<'a>>(
        &'a self,
        b: &mut A,
        n: &'a i32,
        k_in_batch: &'a i32,
        dt: &'a f64,
        (g, gn, gc): (usize, usize, usize),
        cells: &'a i32,
        rec: &'a i32,
    ) {
        self.push_step_head(b, n, k_in_batch, dt);
        self.push_grain_arrays(b);
        b.buf(&self.cell_count[g])
            .buf(&self.cell_items[g])
            .buf(&self.flags[g])
            .buf(&self.cell_count[gn])
            .buf(&self.cell_items[gn])
            .buf(&self.flags[gn])
            .buf(&self.cell_count[gc])
            .buf(&self.flags[gc])
            .val(cells);
        b.buf(&self.errors)
            .val(rec)
            .buf(&self.slot_force)
            .buf(&self.wall_force);
    }

    pub(super) fn launch_counter(&mut self, add: i64) -> Result<()> {
        let mut b = self.stream.launch_builder(&self.k.counter);
        b.arg(&self.counter).arg(&add);
        let cfg = grid(1, 1);
        // SAFETY: dem_counter(long long*, long long).
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(())
    }

    /// Captures `steps` steps (`fused`: of dem_step_fused, else dem_build + dem_step) and the
    /// counter's update into a graph. Capturing launches nothing, so the parity and grid the
    /// launch functions stepped through are restored: the graph starts from the current state,
    /// and returns to it (`steps` is a multiple of both buffer periods).
    pub(super) fn capture(&mut self, steps: usize, fused: bool) -> Result<SendGraph> {
        let (parity, rot) = (self.parity, self.rot);
        self.stream
            .begin_capture(sys::CUstreamCaptureMode::CU_STREAM_CAPTURE_MODE_THREAD_LOCAL)
            .map_err(gpu_err)?;
        let mut res = Ok(());
        for k in 0..steps {
            let last = k + 1 == steps;
            res = res.and_then(|_| {
                if fused {
                    self.launch_fused(k as i32, last)
                } else {
                    self.launch_step(k as i32, last)
                }
            });
        }
        res = res.and_then(|_| self.launch_counter(steps as i64));
        let graph = self
            .stream
            .end_capture(sys::CUgraphInstantiate_flags(0))
            .map_err(gpu_err)?;
        res?;
        self.parity = parity;
        self.rot = rot;
        Ok(SendGraph(graph.ok_or_else(|| {
            gpu_err(CudaError::Graph("stream capture produced no graph"))
        })?))
    }

    /// Advances every silo by `steps` steps: whole batches replay the CUDA graph, the rest
    /// is launched directly; the last step records contact forces for observation.
    pub fn advance(&mut self, steps: u64) -> Result<()> {
        self.advance_steps(steps)?;
        self.check_errors()
    }

    pub(super) fn advance_steps(&mut self, steps: u64) -> Result<()> {
        let mut left = steps;
        while left > 0 {
            // A cooperative launch of up to COOP_STEPS steps: the persistent kernel, else the
            // cooperative one, where this ensemble takes either.
            let cooperative = match (self.persist, self.coop) {
                (Some(cfg), _) => Some((cfg, true)),
                (None, Some(cfg)) => Some((cfg, false)),
                (None, None) => None,
            };
            if let Some((cfg, persist)) = cooperative {
                let k = left.min(COOP_STEPS);
                let launched = if persist {
                    self.launch_persist(cfg, k)?
                } else {
                    self.launch_coop(cfg, k)?
                };
                if !launched {
                    // Another context holds part of the GPU: step with the graph instead.
                    if persist {
                        self.persist = None;
                        self.lanes = self.graph_lanes;
                    } else {
                        self.coop = None;
                    }
                    continue;
                }
                self.launch_counter(k as i64)?;
                left -= k;
                self.step += k;
                continue;
            }
            let (batch, fused) = if self.fused {
                (FUSED_GRAPH_STEPS, true)
            } else {
                (GRAPH_STEPS, false)
            };
            if self.parity == 0 && left >= batch as u64 {
                // One graph per starting grid (the per-step kernels always start from grid 0).
                let key = self.rot;
                if self.graphs[key].is_none() {
                    self.graphs[key] = Some(self.capture(batch, fused)?);
                }
                self.graphs[key]
                    .as_ref()
                    .expect("captured")
                    .0
                    .launch()
                    .map_err(gpu_err)?;
                left -= batch as u64;
                self.step += batch as u64;
            } else {
                if fused {
                    self.launch_fused(0, left == 1)?;
                } else {
                    self.launch_step(0, left == 1)?;
                }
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

    pub(super) fn check_errors(&mut self) -> Result<()> {
        // The earliest of the silos' errors (the lowest silo at a tie).
        let first = self
            .take_errors()?
            .into_iter()
            .min_by_key(|(silo, step, _)| (*step, *silo));
        match first {
            Some((_, _, e)) => Err(e),
            None => Ok(()),
        }
    }

    /// Reads the error records: every silo with an error, in silo order, with the step and the
    /// error of its first ([`first_errors`]); the records are cleared, so that the other silos
    /// can go on.
    pub(super) fn take_errors(&mut self) -> Result<Vec<(usize, u64, DemError)>> {
        let words = self.stream.clone_dtoh(&self.errors).map_err(gpu_err)?;
        let found = first_errors(&words);
        if found.is_empty() {
            return Ok(Vec::new());
        }
        let mut out = Vec::with_capacity(found.len());
        for f in found {
            let grain = self.local(f.grain as i32);
            let err = match f.kind {
                ErrorKind::NonFinite => DemError::NonFinite {
                    step: f.step,
                    grain,
                    what: "a non-finite force or position".into(),
                },
                ErrorKind::Escaped => {
                    // Where the grain is now (it was caught at `step`; the batch went on).
                    let g = f.grain;
                    let at = if g < self.n {
                        self.stream
                            .clone_dtoh(&self.current().slice(6 * g..6 * g + 2))
                            .unwrap_or_else(|_| vec![f64::NAN; 2])
                    } else {
                        vec![f64::NAN; 2]
                    };
                    DemError::Escaped {
                        step: f.step,
                        grain,
                        x: at[0],
                        z: at[1],
                    }
                }
                ErrorKind::Neighbours => DemError::NeighborOverflow {
                    step: f.step,
                    grain,
                    count: SLOTS + 1,
                    max: SLOTS,
                },
                ErrorKind::TooFast => DemError::TooFast {
                    step: f.step,
                    grain,
                    skin: self.models[f.silo].skin,
                },
                ErrorKind::Cell => DemError::CellOverflow {
                    step: f.step,
                    grain,
                    cap: CELL_CAP,
                },
            };
            out.push((f.silo, f.step, err));
        }
        self.stream
            .memcpy_htod(&vec![ERROR_CLEAR; words.len()], &mut self.errors)
            .map_err(gpu_err)?;
        Ok(out)
    }

    /// Advances every active silo by `steps`; a silo whose grains failed is switched off and
    /// returned with its error, the others go on.
    pub fn advance_group(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>> {
        self.advance_steps(steps)?;
        // Each silo keeps its own error records: every silo that failed in the batch is told.
        let mut failed = Vec::new();
        for (silo, _, e) in self.take_errors()? {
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
            .map_err(gpu_err)?;
        // Its rows of the current position buffer copied into the other, so that it reads the
        // same (a failed point's record, its summary) whichever buffer the others' steps leave
        // current; and its step kept.
        let r = self.range(silo);
        let (lo, hi) = (6 * r.start, 6 * r.end);
        let [a, b] = &mut self.pred;
        let (src, dst) = if self.parity == 0 { (b, a) } else { (a, b) };
        if hi > lo {
            self.stream
                .memcpy_dtod(&src.slice(lo..hi), &mut dst.slice_mut(lo..hi))
                .map_err(gpu_err)?;
        }
        self.stopped[silo] = Some(self.step);
        Ok(())
    }

    /// The step of a silo's state: the ensemble's, or the one at which it was switched off.
    pub(super) fn silo_step(&self, silo: usize) -> u64 {
        self.stopped[silo].unwrap_or(self.step)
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
}

/// The fused kernel's grids from the one holding the pending rebuild (`rot`): (read by the
/// rebuild, binned into by the step, cleared for the next step).
pub(super) fn fused_grids(rot: usize) -> (usize, usize, usize) {
    (rot % 3, (rot + 1) % 3, (rot + 2) % 3)
}

/// The kinds of error the kernels record, in their record's order (dem.cu's ERR_*).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum ErrorKind {
    NonFinite,
    Neighbours,
    Cell,
    Escaped,
    TooFast,
}

/// Which of a silo's errors is told when several kinds share its earliest step: the CPU's
/// order of checks (a non-finite state, an escape, a full list, too fast a grain), then the
/// GPU's own full cell.
const ERROR_PRIORITY: [ErrorKind; ERR_KINDS] = [
    ErrorKind::NonFinite,
    ErrorKind::Escaped,
    ErrorKind::Neighbours,
    ErrorKind::TooFast,
    ErrorKind::Cell,
];

/// A silo's first error, decoded from its records.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct FirstError {
    pub(super) silo: usize,
    pub(super) kind: ErrorKind,
    pub(super) step: u64,
    /// The grain (index over the whole ensemble).
    pub(super) grain: usize,
}

/// Decodes the kernels' error records ([`ERR_KINDS`] words a silo, each `step << 32 | grain`
/// of the earliest error of its kind, [`ERROR_CLEAR`] when none): for every silo with an error,
/// in silo order, the kind with the earliest step ([`ERROR_PRIORITY`] at a tie) and the lowest
/// grain at that step.
pub(super) fn first_errors(words: &[u64]) -> Vec<FirstError> {
    let kind_at = |k: usize| match k {
        0 => ErrorKind::NonFinite,
        1 => ErrorKind::Neighbours,
        2 => ErrorKind::Cell,
        3 => ErrorKind::Escaped,
        _ => ErrorKind::TooFast,
    };
    words
        .chunks(ERR_KINDS)
        .enumerate()
        .filter_map(|(silo, rec)| {
            rec.iter()
                .enumerate()
                .filter(|(_, w)| **w != ERROR_CLEAR)
                .min_by_key(|(k, w)| {
                    let rank = ERROR_PRIORITY.iter().position(|p| *p == kind_at(*k));
                    (**w >> 32, rank)
                })
                .map(|(k, w)| FirstError {
                    silo,
                    kind: kind_at(k),
                    step: w >> 32,
                    grain: (w & 0xffff_ffff) as usize,
                })
        })
        .collect()
}

/// Where the cooperative kernel leaves the cell grids of a launch of `steps` steps begun at
/// `parity`: `from[slot]` is the slot (index into `cell_count`, `cell_items`, `flags`) whose
/// buffer must move to `slot` so that the per-step kernels find, at the new parity p', the
/// pending rebuild in slot p' and a clear grid in slot 1 − p' (the third, slot 2, may be dirty:
/// the next cooperative launch clears it before use). Returns (from, p').
pub(super) fn coop_renaming(parity: usize, steps: u64) -> ([usize; 3], usize) {
    // The kernel's grid x is slot [parity, 1 - parity, 2][x].
    let slot_of_grid = [parity, 1 - parity, 2];
    let pending = (steps % 3) as usize;
    let clear = ((steps + 1) % 3) as usize;
    let dirty = ((steps + 2) % 3) as usize;
    let p2 = parity ^ (steps & 1) as usize;
    let mut from = [0; 3];
    from[p2] = slot_of_grid[pending];
    from[1 - p2] = slot_of_grid[clear];
    from[2] = slot_of_grid[dirty];
    (from, p2)
}

/// Moves `a[from[i]]` to `a[i]` for every i (`from` a permutation of 0, 1, 2), by swaps.
pub(super) fn rename<T>(a: &mut [T; 3], from: [usize; 3]) {
    // held[i]: the original index of the element now at i.
    let mut held = [0, 1, 2];
    for (i, &want) in from.iter().enumerate() {
        let at = (i..3)
            .find(|&j| held[j] == want)
            .expect("`from` is a permutation");
        a.swap(i, at);
        held.swap(i, at);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Grid {
        /// Binned by the last step, its rebuild (if flagged) not done yet.
        Pending,
        Clear,
        /// Read by a rebuild, not cleared.
        Dirty,
    }

    /// The per-step protocol and the cooperative kernel's rotation, followed grid by grid:
    /// after any launch of any length from either parity, the renamed grids are where the next
    /// per-step launch (dem_build at parity p': reads slot p', clears slot 1 − p'; then
    /// dem_step bins into slot 1 − p') and the next cooperative launch (grid 0 = slot p',
    /// grid 1 = slot 1 − p' clear, grid 2 cleared at its first step) expect them.
    #[test]
    fn the_cooperative_launch_leaves_the_grids_where_the_step_kernels_look() {
        for parity in 0..2 {
            for steps in 1..=12u64 {
                // Before the kernel: the pending rebuild in slot parity, slot 1 − parity clear
                // (launch_coop clears it), slot 2 whatever a launch left.
                let mut slots = [Grid::Dirty; 3];
                slots[parity] = Grid::Pending;
                slots[1 - parity] = Grid::Clear;
                let slot_of_grid = [parity, 1 - parity, 2];
                let mut grid: [Grid; 3] = std::array::from_fn(|x| slots[slot_of_grid[x]]);
                for j in 0..steps as usize {
                    let (g, gn, gc) = (j % 3, (j + 1) % 3, (j + 2) % 3);
                    assert_eq!(
                        grid[g],
                        Grid::Pending,
                        "step {j} reads what it must rebuild from"
                    );
                    grid[g] = Grid::Dirty;
                    grid[gc] = Grid::Clear;
                    assert_eq!(grid[gn], Grid::Clear, "step {j} bins into a clear grid");
                    grid[gn] = Grid::Pending;
                }
                let mut after: [Grid; 3] = std::array::from_fn(|s| {
                    grid[slot_of_grid.iter().position(|&x| x == s).unwrap()]
                });
                let (from, p2) = coop_renaming(parity, steps);
                rename(&mut after, from);
                assert_eq!(p2, parity ^ (steps as usize & 1));
                assert_eq!(after[p2], Grid::Pending, "parity {parity}, {steps} steps");
                assert_eq!(after[1 - p2], Grid::Clear, "parity {parity}, {steps} steps");
            }
        }
    }

    /// The fused kernel's rotation from the upload's state (grid 0 binned, its flag cleared;
    /// grids 1 and 2 clear): every launch rebuilds from a grid the step before binned, bins into
    /// a clear one, and a captured graph of FUSED_GRAPH_STEPS returns to its starting grid and
    /// parity, so it can be replayed.
    #[test]
    fn the_fused_rotation_reads_binned_grids_and_bins_into_clear_ones() {
        let mut grids = [Grid::Pending, Grid::Clear, Grid::Clear];
        let mut rot = 0;
        for step in 0..(3 * FUSED_GRAPH_STEPS) {
            let (g, gn, gc) = fused_grids(rot);
            assert_eq!(grids[g], Grid::Pending, "step {step}");
            grids[g] = Grid::Dirty;
            grids[gc] = Grid::Clear;
            assert_eq!(grids[gn], Grid::Clear, "step {step}");
            grids[gn] = Grid::Pending;
            rot = gn;
        }
        assert_eq!(rot, 0);
        assert!(FUSED_GRAPH_STEPS.is_multiple_of(6));
    }

    /// Fused launches (one step each) and persistent launches (`launch_persist`: k steps of
    /// dem_steps_persist_*, binning every step or only when a rebuild is due), mixed, with
    /// rebuild flags at arbitrary steps, from the upload's state (grid 0 binned, 1 and 2 clear):
    /// a rebuild always reads a grid binned with the centres it starts from, binning is always
    /// into a clear grid, and every launch leaves grid `rot` binned with the current centres and
    /// grid rot + 1 clear, as the next launch of either kind expects. The model follows the
    /// kernels' code step by step (dem.cu, steps_persist_lanes).
    #[test]
    fn fused_and_persistent_launches_follow_one_another() {
        #[derive(Debug, Clone, Copy, PartialEq)]
        enum G {
            Clear,
            /// Binned with the centres of this step.
            Binned(u64),
            /// Not clear and not needed (read by a rebuild, or binned with old centres).
            Dirty,
        }
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for _trial in 0..200 {
            let mut grids = [G::Binned(0), G::Clear, G::Clear];
            let (mut rot, mut cur) = (0usize, 0u64);
            for launch in 0..12 {
                let kind = next() % 3; // 0 fused, 1 persistent binning every step, 2 lazy
                let steps = if kind == 0 { 1 } else { 1 + next() % 7 };
                let view: [usize; 3] = [rot, (rot + 1) % 3, (rot + 2) % 3];
                for j in 0..steps as usize {
                    let flag = next() % 3 == 0;
                    let (g, gn, gc) = if kind == 0 {
                        fused_grids(rot)
                    } else {
                        (view[j % 3], view[(j + 1) % 3], view[(j + 2) % 3])
                    };
                    let at = format!("launch {launch} (kind {kind}) step {j}");
                    grids[gc] = G::Clear;
                    let lazy = kind == 2;
                    if lazy && j > 0 && flag {
                        assert_eq!(grids[g], G::Clear, "{at}: lazy binning into a used grid");
                        grids[g] = G::Binned(cur);
                    }
                    if flag {
                        assert_eq!(grids[g], G::Binned(cur), "{at}: a rebuild from old centres");
                    }
                    if !lazy || j == 0 || flag {
                        grids[g] = G::Dirty;
                    }
                    cur += 1;
                    if !lazy || j + 1 == steps as usize {
                        assert_eq!(grids[gn], G::Clear, "{at}: binning into a used grid");
                        grids[gn] = G::Binned(cur);
                    }
                    if kind == 0 {
                        rot = gn;
                    }
                }
                if kind != 0 {
                    rot = (rot + steps as usize) % 3;
                }
                assert_eq!(grids[rot], G::Binned(cur), "after launch {launch}");
                assert_eq!(grids[(rot + 1) % 3], G::Clear, "after launch {launch}");
            }
        }
    }

    /// The per-step launches (`launch_step`: dem_build at parity p reads slot p and clears
    /// slot 1 − p, then dem_step bins into slot 1 − p; slot p is left as the rebuild read it)
    /// and cooperative launches (`launch_coop`: slot 1 − p cleared, the kernel, then
    /// `coop_renaming`), mixed in every order from the upload's state (slot 0 binned, slot 1
    /// cleared by the upload's build, slot 2 never used): a rebuild always reads the grid of the
    /// centres it starts from, and a step always bins into a clear grid.
    #[test]
    fn per_step_and_cooperative_launches_follow_one_another() {
        // Each pattern: true = a cooperative launch of `len` steps, false = one per-step launch.
        for pattern in 0u32..64 {
            let mut slots = [Grid::Pending, Grid::Clear, Grid::Clear];
            let mut parity = 0;
            for bit in 0..6 {
                if pattern >> bit & 1 == 0 {
                    assert_eq!(
                        slots[parity],
                        Grid::Pending,
                        "pattern {pattern:b}, launch {bit}"
                    );
                    slots[parity] = Grid::Dirty;
                    slots[1 - parity] = Grid::Clear;
                    slots[1 - parity] = Grid::Pending;
                    parity = 1 - parity;
                } else {
                    let steps = 1 + (pattern as u64 + bit) % 5;
                    // launch_coop clears slot 1 − parity first.
                    slots[1 - parity] = Grid::Clear;
                    let slot_of_grid = [parity, 1 - parity, 2];
                    let mut grid: [Grid; 3] = std::array::from_fn(|x| slots[slot_of_grid[x]]);
                    for j in 0..steps as usize {
                        let (g, gn, gc) = (j % 3, (j + 1) % 3, (j + 2) % 3);
                        assert_eq!(grid[g], Grid::Pending, "pattern {pattern:b}, launch {bit}");
                        grid[g] = Grid::Dirty;
                        grid[gc] = Grid::Clear;
                        assert_eq!(grid[gn], Grid::Clear, "pattern {pattern:b}, launch {bit}");
                        grid[gn] = Grid::Pending;
                    }
                    for (x, &s) in slot_of_grid.iter().enumerate() {
                        slots[s] = grid[x];
                    }
                    let (from, p2) = coop_renaming(parity, steps);
                    rename(&mut slots, from);
                    parity = p2;
                }
            }
        }
    }

    #[test]
    fn each_silo_tells_its_earliest_error_whatever_came_after() {
        let w = |step: u64, grain: u64| step << 32 | grain;
        let c = ERROR_CLEAR;
        // Silo 0: an escape of grain 60 at step 120 821, then one of grain 37 at 120 844
        // (kept apart by the 64-bit minimum: the earlier step wins, not the lower grain), and
        // a full cell later still. Silo 1: nothing. Silo 2: a non-finite grain and a full list
        // at one step (the non-finite state is told, as on the CPU); a full cell earlier.
        let escaped = w(120_821, 60).min(w(120_844, 37));
        let words = [
            c,
            c,
            w(121_000, 5),
            escaped,
            c,
            c,
            c,
            c,
            c,
            c,
            w(9, 300),
            w(9, 301),
            c,
            c,
            c,
        ];
        let found = first_errors(&words);
        assert_eq!(
            found,
            [
                FirstError {
                    silo: 0,
                    kind: ErrorKind::Escaped,
                    step: 120_821,
                    grain: 60
                },
                FirstError {
                    silo: 2,
                    kind: ErrorKind::NonFinite,
                    step: 9,
                    grain: 300
                },
            ]
        );
        let mut late = words;
        late[12] = w(8, 302); // a full cell before: the earliest step is told
        assert_eq!(first_errors(&late)[1].kind, ErrorKind::Cell);
        assert_eq!(first_errors(&late)[1].step, 8);
        assert!(first_errors(&[c; 10]).is_empty());
    }

    #[test]
    fn rename_moves_each_element_to_its_place() {
        for from in [
            [0, 1, 2],
            [1, 0, 2],
            [2, 1, 0],
            [1, 2, 0],
            [2, 0, 1],
            [0, 2, 1],
        ] {
            let mut a = ['a', 'b', 'c'];
            rename(&mut a, from);
            let want: Vec<char> = from.iter().map(|&i| ['a', 'b', 'c'][i]).collect();
            assert_eq!(a.to_vec(), want, "{from:?}");
        }
    }
}
