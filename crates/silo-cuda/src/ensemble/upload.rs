//! Layout and upload: the ensemble's device arrays built from one snapshot per silo (validated
//! as the CPU backend's upload), and the contact history placed in the list slots.

use super::*;

impl CudaEnsemble {
    /// Uploads one snapshot per silo (all at the same step, with the same dt) to GPU 0.
    pub fn new(models: &[Model], snapshots: &[Snapshot]) -> Result<CudaEnsemble> {
        Self::on_device(models, snapshots, 0)
    }

    /// The same on GPU `ordinal` (as the driver numbers the visible devices:
    /// `CUDA_VISIBLE_DEVICES` applies). The trajectories do not depend on the device.
    pub fn on_device(
        models: &[Model],
        snapshots: &[Snapshot],
        ordinal: usize,
    ) -> Result<CudaEnsemble> {
        Self::checked(models, snapshots, ordinal)?;
        // The tuning variables, read (and refused when wrong) before anything is allocated.
        let tuning = Tuning::read().map_err(gpu_err)?;
        Self::open(models, snapshots, ordinal, &tuning)
    }

    /// Whether GPU `ordinal` is there and the silos can be uploaded together (one model per
    /// snapshot, the same dt and step, each snapshot fit to upload), before a context is opened.
    pub(super) fn checked(models: &[Model], snapshots: &[Snapshot], ordinal: usize) -> Result<()> {
        // Counting the devices opens no context (device_available would open GPU 0's).
        let count = crate::device_count().map_err(|m| gpu_err(CudaError::NoDevice(m)))?;
        if count == 0 {
            return Err(gpu_err(CudaError::NoDevice(
                "the CUDA driver reports no device".into(),
            )));
        }
        if ordinal >= count {
            return Err(gpu_err(CudaError::NoDevice(format!(
                "there is no GPU {ordinal}: {count} visible (numbered from 0)"
            ))));
        }
        check_silos(models, snapshots)
    }

    /// Opens GPU `ordinal`'s context, loads the kernels of the silos' size and uploads them, as
    /// `tuning` says; the silos were [`CudaEnsemble::checked`].
    pub(super) fn open(
        models: &[Model],
        snapshots: &[Snapshot],
        ordinal: usize,
        tuning: &Tuning,
    ) -> Result<CudaEnsemble> {
        let grains: usize = snapshots.iter().map(|s| s.grains.len()).sum();
        let ctx = CudaContext::new(ordinal).map_err(gpu_err)?;
        // SAFETY: one stream does all the work, so cudarc's cross-stream event tracking is not
        // needed; it must be off for stream capture (CRATES.md).
        unsafe { ctx.disable_event_tracking() };
        let k = load_kernels(&ctx, tuning.variant(grains))?;
        Self::assemble(models, snapshots, ordinal, ctx, k, tuning)
    }

    /// Lays out and uploads the silos on context `ctx` of GPU `ordinal`, stepped by kernels `k`
    /// (compiled for `tuning.variant` of their grains), with every launch choice `tuning` makes for
    /// their size: the ensemble's construction, and its compaction (`CudaGroup`), which hands
    /// over the context and kernels it already has. The silos were checked by the caller
    /// ([`CudaEnsemble::checked`]; a compaction's are the ensemble's own, downloaded).
    pub(super) fn assemble(
        models: &[Model],
        snapshots: &[Snapshot],
        ordinal: usize,
        ctx: Arc<CudaContext>,
        k: Kernels,
        tuning: &Tuning,
    ) -> Result<CudaEnsemble> {
        let dt = models[0].dt;
        let step = snapshots[0].step;
        let grains: usize = snapshots.iter().map(|s| s.grains.len()).sum();
        let variant = tuning.variant(grains);
        if k.variant != variant {
            return Err(gpu_err(CudaError::Compile(format!(
                "the kernels handed over were compiled for {:?}, an ensemble of {grains} grains takes {variant:?}",
                k.variant
            ))));
        }
        let block = tuning.block;
        let lanes = tuning.lanes.lanes(grains);
        let fused = fused_wanted(tuning.fused, lanes, grains);
        let stream = ctx.new_stream().map_err(gpu_err)?;
        let (major, minor) = ctx.compute_capability().map_err(gpu_err)?;
        let device = format!(
            "{} (sm_{major}{minor}, GPU {ordinal})",
            ctx.name().map_err(gpu_err)?
        );

        // Host-side layout of all silos.
        let n = grains;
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
                cap: m.law.cap.code(),
                index: si as i32,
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
        // The predictor of the first step (silo_dem::integrator::predicted, as the CPU's).
        let mut pred = vec![0.0; 6 * n];
        // Between steps the current centres live in the predictor buffer the last step read:
        // pred[1] at parity 0.
        let mut cur = vec![0.0; 6 * n];
        for i in 0..n {
            cur[6 * i] = pos[2 * i];
            cur[6 * i + 1] = pos[2 * i + 1];
            cur[6 * i + 5] = radius[i];
            let v = [vel[3 * i], vel[3 * i + 1], vel[3 * i + 2]];
            let a = [acc[3 * i], acc[3 * i + 1], acc[3 * i + 2]];
            let p =
                silo_dem::integrator::predicted(pos[2 * i], pos[2 * i + 1], v, a, radius[i], dt);
            pred[6 * i..6 * i + 6].copy_from_slice(&p);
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
            cell_count: [zeros_i(cells)?, zeros_i(cells)?, zeros_i(cells)?],
            cell_items: [
                zeros_i(cells * CELL_CAP)?,
                zeros_i(cells * CELL_CAP)?,
                zeros_i(cells * CELL_CAP)?,
            ],
            total_cells: cells,
            flags: [
                st.clone_htod(&[1i32]).map_err(gpu_err)?,
                zeros_i(1)?,
                zeros_i(1)?,
            ],
            // Two 64-bit words (the voting barrier's; the counting one uses the first 32 bits).
            barrier: st.alloc_zeros::<u32>(4).map_err(gpu_err)?,
            coop: None,
            persist: None,
            persist_carry: tuning.persist_carry,
            persist_lazy: tuning.persist_lazy,
            persist_vote: tuning.persist_vote,
            persist_defer: tuning.persist_defer,
            errors: st
                .clone_htod(&vec![ERROR_CLEAR; ERR_KINDS * params.len()])
                .map_err(gpu_err)?,
            counter: st.clone_htod(&[step as i64]).map_err(gpu_err)?,
            slot_force: zeros_f(2 * SLOTS * n)?,
            wall_force: zeros_f(6 * n)?,
            sums: zeros_f(8 * params.len())?,
            ctx: ctx.clone(),
            stream: stream.clone(),
            k,
            device,
            ordinal,
            n,
            dt,
            models: models.to_vec(),
            bases: snapshots.iter().map(|s| s.base).collect(),
            params,
            parity: 0,
            step,
            stale: vec![true; snapshots.len()],
            stopped: vec![None; snapshots.len()],
            sums_cache: None,
            graphs: [None, None, None],
            fused,
            rot: 0,
            block,
            // The fused kernel bins at every step with one thread a grain.
            lazy_bin: tuning.bin.lazy(n) && !fused,
            variant,
            lanes,
            graph_lanes: lanes,
            flagged_cfg: grid(n, block),
            observe_streams: tuning.observe_streams,
            side: Vec::new(),
            packed_download: tuning.packed_download,
        };
        if tuning.stride.wanted(n) {
            e.flagged_cfg = e.strided_config()?;
        }
        if !e.fused {
            e.coop = e.coop_config(tuning.coop, tuning.coop_block)?;
        } else if e.lanes > 1 {
            // The persistent kernel with the first threads a grain it fits with (eight for a
            // small system under auto lanes, else those chosen); should a launch be refused
            // later, the graph takes over with the lanes chosen by size.
            let chosen = e.lanes;
            for lanes in persist_lanes(tuning.lanes, tuning.persist, n, chosen) {
                e.lanes = lanes;
                e.persist =
                    e.persist_config(tuning.persist, persist_block(tuning.persist_block, lanes))?;
                if e.persist.is_some() {
                    break;
                }
            }
            if e.persist.is_none() {
                e.lanes = chosen;
            }
            e.graph_lanes = chosen;
        }
        // Bin and build the lists at the predicted centres, then place the history.
        e.launch_bin()?;
        // Labelled as the CPU labels its upload's rebuild: at the snapshot's step (dem_build
        // labels the rebuild of batch offset k with step counter + k + 2).
        e.launch_build(-2)?;
        // The lists are fresh: no rebuild is pending before the first step. (The fused kernel
        // starts from grid 0 too, `rot` = 0: grid 1 was cleared by the build, grid 2 never used.)
        e.stream
            .memcpy_htod(&[0i32], &mut e.flags[0])
            .map_err(gpu_err)?;
        e.check_errors()?;
        e.load_history(snapshots)?;
        Ok(e)
    }

    /// `dem_build` and `dem_bin_due` on at most as many blocks as the card holds at once
    /// (SILO_CUDA_STRIDE): the fewer of a thread a grain and the card's multiprocessors times the
    /// blocks of the more demanding of the two that fit on one.
    fn strided_config(&self) -> Result<LaunchConfig> {
        let sms = self
            .ctx
            .attribute(sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_MULTIPROCESSOR_COUNT)
            .map_err(gpu_err)? as u32;
        let mut per_sm = u32::MAX;
        for f in [&self.k.build, &self.k.bin_due] {
            per_sm = per_sm.min(
                f.occupancy_max_active_blocks_per_multiprocessor(self.block, 0, None)
                    .map_err(gpu_err)?,
            );
        }
        let mut cfg = grid(self.n, self.block);
        cfg.grid_dim.0 = cfg.grid_dim.0.min((sms * per_sm.max(1)).max(1));
        Ok(cfg)
    }

    /// The cooperative kernel's launch shape (`threads` a block), where `setting` wants it for
    /// this ensemble and every block fits on the GPU at once.
    fn coop_config(&self, setting: Switch, threads: u32) -> Result<Option<LaunchConfig>> {
        if !setting.wanted(self.n) {
            return Ok(None);
        }
        self.resident_config(&self.k.coop, self.n, threads)
    }

    /// The persistent kernel's launch shape (`lanes` threads a grain, `threads` a block), where
    /// `setting` wants it for this ensemble and every block fits on the GPU at once.
    fn persist_config(&self, setting: Switch, threads: u32) -> Result<Option<LaunchConfig>> {
        if !setting.wanted(self.n) {
            return Ok(None);
        }
        let f = match self.persist_kernel() {
            Some(f) => f,
            None => return Ok(None),
        };
        self.resident_config(f, self.lanes as usize * self.n, threads)
    }

    /// The persistent kernel for this ensemble's threads a grain, SILO_CUDA_PERSIST_CARRY and
    /// SILO_CUDA_PERSIST_BIN (none with a thread a grain; without carrying it bins every step).
    pub(super) fn persist_kernel(&self) -> Option<&cudarc::driver::CudaFunction> {
        let k = &self.k;
        let lazy = (self.persist_vote, self.persist_defer);
        match (self.lanes, self.persist_carry, self.persist_lazy) {
            (2, true, true) => Some(match lazy {
                (true, true) => &k.persist_l2,
                (false, false) => &k.persist_flag_l2,
                (true, false) => &k.persist_vote_l2,
                (false, true) => &k.persist_defer_l2,
            }),
            (4, true, true) => Some(match lazy {
                (true, true) => &k.persist_l4,
                (false, false) => &k.persist_flag_l4,
                (true, false) => &k.persist_vote_l4,
                (false, true) => &k.persist_defer_l4,
            }),
            (8, true, true) if lazy == (true, true) => Some(&k.persist_l8),
            (2, true, false) => Some(&k.persist_every_l2),
            (4, true, false) => Some(&k.persist_every_l4),
            (2, false, _) => Some(&k.reload_l2),
            (4, false, _) => Some(&k.reload_l4),
            _ => None,
        }
    }

    /// A launch of `f` over `total` threads, `threads` a block, if the device launches
    /// cooperatively and every block fits on it at once (what a grid barrier requires).
    fn resident_config(
        &self,
        f: &cudarc::driver::CudaFunction,
        total: usize,
        threads: u32,
    ) -> Result<Option<LaunchConfig>> {
        let attr = |a| self.ctx.attribute(a).map_err(gpu_err);
        if attr(sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_COOPERATIVE_LAUNCH)? == 0 {
            return Ok(None);
        }
        let sms = attr(sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_MULTIPROCESSOR_COUNT)? as u32;
        let per_sm = f
            .occupancy_max_active_blocks_per_multiprocessor(threads, 0, None)
            .map_err(gpu_err)?;
        let cfg = grid(total, threads);
        Ok((cfg.grid_dim.0 <= per_sm * sms).then_some(cfg))
    }

    pub(super) fn load_history(&mut self, snapshots: &[Snapshot]) -> Result<()> {
        let n = self.n;
        let ids = self.stream.clone_dtoh(&self.ids).map_err(gpu_err)?;
        let len = self.stream.clone_dtoh(&self.len).map_err(gpu_err)?;
        let mut zeta = vec![0.0; SLOTS * n];
        let mut wall = vec![0.0; 3 * n];
        for (si, s) in snapshots.iter().enumerate() {
            let g0 = self.params[si].grain0 as usize;
            let put = |i: usize, j: usize, z: f64| -> bool {
                let (gi, gj) = (g0 + i, (g0 + j) as u32);
                match (0..len[gi] as usize).find(|&k| ids[k * n + gi] == gj) {
                    Some(k) => {
                        zeta[k * n + gi] = z;
                        true
                    }
                    None => false,
                }
            };
            s.history
                .place(s.grains.len(), put, |i, w, z| wall[w * n + g0 + i] = z)?;
        }
        self.stream
            .memcpy_htod(&zeta, &mut self.zeta)
            .map_err(gpu_err)?;
        self.stream
            .memcpy_htod(&wall, &mut self.wall_zeta)
            .map_err(gpu_err)?;
        Ok(())
    }
}

/// One model per snapshot, all at the same step with the same dt, each snapshot fit to upload.
fn check_silos(models: &[Model], snapshots: &[Snapshot]) -> Result<()> {
    if models.is_empty() || models.len() != snapshots.len() {
        return Err(DemError::StateMismatch(
            "an ensemble needs one model per snapshot".into(),
        ));
    }
    let (dt, step) = (models[0].dt, snapshots[0].step);
    for (m, s) in models.iter().zip(snapshots) {
        if m.dt != dt || s.step != step {
            return Err(DemError::StateMismatch(
                "all silos of an ensemble must share dt and the step count".into(),
            ));
        }
        s.check_upload(m.radius_max)?;
    }
    Ok(())
}

/// Compiles (or takes from the process's cache) the kernels of `variant` for the card of `ctx`
/// and loads them into `ctx`.
pub(super) fn load_kernels(ctx: &Arc<CudaContext>, variant: Variant) -> Result<Kernels> {
    let (major, minor) = ctx.compute_capability().map_err(gpu_err)?;
    let ptx = compile_ptx_with("compute_90", variant)
        .or_else(|_| compile_ptx_with(&format!("compute_{major}{minor}"), variant));
    let ptx = ptx.map_err(|m| gpu_err(CudaError::Compile(m)))?;
    load_module(ctx, variant, cudarc::nvrtc::Ptx::from_src(ptx))
}

/// The kernels of `variant` compiled by NVRTC to machine code for the card of `ctx`
/// ([`crate::kernels::compile_cubin_with`]), loaded into `ctx`: what a compaction's kernels are
/// preloaded from, on a thread of their own, without the driver holding the context for seconds
/// to compile PTX.
pub(super) fn load_kernels_cubin(ctx: &Arc<CudaContext>, variant: Variant) -> Result<Kernels> {
    let (major, minor) = ctx.compute_capability().map_err(gpu_err)?;
    let bin = crate::kernels::compile_cubin_with(&format!("sm_{major}{minor}"), variant)
        .map_err(|m| gpu_err(CudaError::Compile(m)))?;
    load_module(ctx, variant, cudarc::nvrtc::Ptx::from_binary(bin))
}

/// Loads a module of every kernel, compiled for `variant`, into `ctx`.
fn load_module(
    ctx: &Arc<CudaContext>,
    variant: Variant,
    code: cudarc::nvrtc::Ptx,
) -> Result<Kernels> {
    let module = ctx.load_module(code).map_err(gpu_err)?;
    let f = |name: &str| module.load_function(name).map_err(gpu_err);
    Ok(Kernels {
        variant,
        step: f("dem_step")?,
        step_l2: f("dem_step_l2")?,
        step_l4: f("dem_step_l4")?,
        step_l8: f("dem_step_l8")?,
        step_fused: f("dem_step_fused")?,
        step_fused_l2: f("dem_step_fused_l2")?,
        step_fused_l4: f("dem_step_fused_l4")?,
        step_fused_l8: f("dem_step_fused_l8")?,
        coop: f("dem_steps_coop")?,
        persist_l2: f("dem_steps_persist_l2")?,
        persist_l4: f("dem_steps_persist_l4")?,
        persist_l8: f("dem_steps_persist_l8")?,
        persist_flag_l2: f("dem_steps_persist_flag_l2")?,
        persist_flag_l4: f("dem_steps_persist_flag_l4")?,
        persist_vote_l2: f("dem_steps_persist_vote_l2")?,
        persist_vote_l4: f("dem_steps_persist_vote_l4")?,
        persist_defer_l2: f("dem_steps_persist_defer_l2")?,
        persist_defer_l4: f("dem_steps_persist_defer_l4")?,
        persist_every_l2: f("dem_steps_persist_every_l2")?,
        persist_every_l4: f("dem_steps_persist_every_l4")?,
        reload_l2: f("dem_steps_reload_l2")?,
        reload_l4: f("dem_steps_reload_l4")?,
        bin: f("dem_bin")?,
        bin_due: f("dem_bin_due")?,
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
    })
}
