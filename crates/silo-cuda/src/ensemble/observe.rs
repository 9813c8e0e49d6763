//! Observation and download: forces recorded on the device, the contact-resolved measurements
//! reduced on the GPU (measure.cu), and the host path kept as the reference.

use super::*;

/// An observation between its launches and its copies back ([`CudaEnsemble::observe_many`]).
enum Launched {
    /// Taken on the host path when finished.
    Host,
    /// The scalars, and the measurements still on the GPU.
    Gpu(Box<OnGpu>),
}

/// The scalars of a launched observation, and its measurements still on the GPU.
struct OnGpu {
    o: Observation,
    stress: Option<StressLaunched>,
    list: Option<WallList>,
    profile: Option<ProfileLaunched>,
    psi6: Option<CudaSlice<f64>>,
}

/// The list slots some grain uses, of lists of lengths `len`: only those are copied back.
fn used_slots(len: &[u32]) -> usize {
    len.iter()
        .map(|&l| l as usize)
        .max()
        .unwrap_or(0)
        .min(SLOTS)
}

/// A launched stress field: its output (σxx, σxz, σzx, σzz planes) and shape.
struct StressLaunched {
    out: CudaSlice<f64>,
    nc: usize,
    rows: usize,
    h: f64,
    base_z: f64,
}

/// A launched wall profile: its output (four planes of `nb` bins).
struct ProfileLaunched {
    out: CudaSlice<f64>,
    nb: usize,
    bin: f64,
}

impl CudaEnsemble {
    /// Copies rows `r` (of `width` values each) of a grain-major array to the host.
    fn rows_dtoh<T: cudarc::driver::DeviceRepr + Default + Clone>(
        &self,
        s: &CudaSlice<T>,
        r: &std::ops::Range<usize>,
        width: usize,
    ) -> Result<Vec<T>> {
        if r.is_empty() {
            return Ok(Vec::new());
        }
        self.stream
            .clone_dtoh(&s.slice(width * r.start..width * r.end))
            .map_err(gpu_err)
    }

    /// Copies grains `r` of the first `planes` planes of a plane-major array (entry
    /// `k·n·width + i·width + c` for plane k, grain i) to the host, plane after plane: the
    /// silo's part of the lists, histories and recorded forces, not the whole ensemble's.
    fn planes_dtoh<T: cudarc::driver::DeviceRepr + Default + Clone>(
        &self,
        s: &CudaSlice<T>,
        r: &std::ops::Range<usize>,
        planes: usize,
        width: usize,
    ) -> Result<Vec<T>> {
        let mut out = Vec::with_capacity(planes * r.len() * width);
        for k in 0..planes {
            let at = k * self.n;
            out.extend(self.rows_dtoh(s, &(at + r.start..at + r.end), width)?);
        }
        Ok(out)
    }

    /// Downloads one silo's full state (only its grains are copied).
    pub fn download(&self, silo: usize) -> Result<Snapshot> {
        let r = self.range(silo);
        let m = r.len();
        let cur = self.rows_dtoh(self.current(), &r, 6)?;
        let (vel, acc) = (
            self.rows_dtoh(&self.vel, &r, 3)?,
            self.rows_dtoh(&self.acc, &r, 3)?,
        );
        let theta = self.rows_dtoh(&self.theta, &r, 1)?;
        let (mass, inertia) = (
            self.rows_dtoh(&self.mass, &r, 1)?,
            self.rows_dtoh(&self.inertia, &r, 1)?,
        );
        let len = self.rows_dtoh(&self.len, &r, 1)?;
        let used = used_slots(&len);
        let ids = self.planes_dtoh(&self.ids, &r, used, 1)?;
        let zeta = self.planes_dtoh(&self.zeta, &r, used, 1)?;
        let wall = self.planes_dtoh(&self.wall_zeta, &r, 3, 1)?;
        let g0 = r.start;
        let mut g = GrainState::default();
        let mut h = ContactHistory::default();
        for li in 0..m {
            let i = g0 + li;
            g.x.push(cur[6 * li]);
            g.z.push(cur[6 * li + 1]);
            g.theta.push(theta[li]);
            g.vx.push(vel[3 * li]);
            g.vz.push(vel[3 * li + 1]);
            g.omega.push(vel[3 * li + 2]);
            g.ax.push(acc[3 * li]);
            g.az.push(acc[3 * li + 1]);
            g.alpha.push(acc[3 * li + 2]);
            g.radius.push(cur[6 * li + 5]);
            g.mass.push(mass[li]);
            g.inertia.push(inertia[li]);
            for k in 0..len[li] as usize {
                let j = ids[k * m + li] as usize;
                let z = zeta[k * m + li];
                if i < j && z != 0.0 {
                    h.pairs.push(((i - g0) as u32, (j - g0) as u32, z));
                }
            }
            for w in 0..3 {
                let z = wall[w * m + li];
                if z != 0.0 {
                    h.walls.push(((i - g0) as u32, w as u8, z));
                }
            }
        }
        let step = self.silo_step(silo);
        Ok(Snapshot {
            step,
            time: step as f64 * self.dt,
            base: self.bases[silo],
            grains: g,
            history: h,
        })
    }

    /// Records the contact forces of a silo's current state if the last step did not (after
    /// an upload, or a change of its base velocity). Only that silo's grains are re-evaluated:
    /// the others keep the forces their last step recorded, as they would alone.
    pub(super) fn ensure_recorded(&mut self, silo: usize) -> Result<()> {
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
        let p = self.observe_launch(silo, req)?;
        self.observe_finish(silo, req, p)
    }

    /// [`CudaEnsemble::observe`] of each request (silo, what), in their order: every request's
    /// kernels are launched before any result is copied back, so the card waits for the host
    /// once, not once per measurement. Each result is the same as `observe`'s.
    pub fn observe_many(&mut self, reqs: &[(usize, ObserveRequest)]) -> Vec<Result<Observation>> {
        let launched: Vec<Result<Launched>> = reqs
            .iter()
            .map(|(silo, req)| self.observe_launch(*silo, req))
            .collect();
        reqs.iter()
            .zip(launched)
            .map(|((silo, req), p)| p.and_then(|p| self.observe_finish(*silo, req, p)))
            .collect()
    }

    /// The first half of an observation: its scalars, and the kernels of its contact-resolved
    /// measurements launched (their results still on the GPU).
    fn observe_launch(&mut self, silo: usize, req: &ObserveRequest) -> Result<Launched> {
        if silo >= self.params.len() {
            return Err(DemError::InvalidParameter {
                name: "silo",
                value: silo as f64,
                reason: format!("the ensemble has {} silos", self.params.len()),
            });
        }
        let fine = req.stress.is_some_and(|(nc, _)| {
            let h = self.models[silo].width / nc.max(1) as f64;
            4.0 + 4.0 * self.models[silo].radius_max / h > (MAX_CUTS - 4) as f64
        });
        if req.contacts || fine || self.range(silo).is_empty() {
            return Ok(Launched::Host);
        }
        let o = self.observe_scalars(silo)?;
        let stress = match req.stress {
            Some((nc, assignment)) => Some(self.stress_launch(silo, &o, nc.max(1), assignment)?),
            None => None,
        };
        let mut list = None;
        let mut profile = None;
        if req.wall_profile.is_some() || req.wall_contacts {
            let l = self.wall_list(silo, o.base_z)?;
            if let Some(bin) = req.wall_profile {
                profile = Some(self.profile_launch(&l, o.column_height, bin)?);
            }
            list = Some(l);
        }
        let psi6 = if req.psi6 {
            Some(self.psi6_launch(silo)?)
        } else {
            None
        };
        Ok(Launched::Gpu(Box::new(OnGpu {
            o,
            stress,
            list,
            profile,
            psi6,
        })))
    }

    /// The second half: the launched measurements' results copied back into the observation.
    fn observe_finish(
        &mut self,
        silo: usize,
        req: &ObserveRequest,
        p: Launched,
    ) -> Result<Observation> {
        let Launched::Gpu(p) = p else {
            return self.observe_host(silo, req);
        };
        let OnGpu {
            mut o,
            stress,
            list,
            profile,
            psi6,
        } = *p;
        if let Some(s) = stress {
            o.stress = Some(self.stress_finish(s)?);
        }
        if let Some(p) = profile {
            o.wall_profile = Some(self.profile_finish(p)?);
        }
        if let (Some(l), true) = (&list, req.wall_contacts) {
            o.wall_contacts = Some(self.download_wall_list(l)?);
        }
        if let Some(p) = psi6 {
            o.psi6 = Some(self.psi6_finish(p)?);
        }
        Ok(o)
    }

    /// The scalars of an observation (forces, energy, height), reduced on the GPU.
    pub(super) fn observe_scalars(&mut self, silo: usize) -> Result<Observation> {
        self.ensure_recorded(silo)?;
        let step = self.silo_step(silo);
        let base_z = self.bases[silo].height(step, self.dt);
        let sums = self.reduce()?;
        let s = &sums[8 * silo..8 * silo + 8];
        Ok(Observation {
            step,
            time: step as f64 * self.dt,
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

    fn stress_launch(
        &mut self,
        silo: usize,
        o: &Observation,
        nc: usize,
        assignment: StressAssignment,
    ) -> Result<StressLaunched> {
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
        Ok(StressLaunched {
            out,
            nc,
            rows,
            h,
            base_z: o.base_z,
        })
    }

    fn stress_finish(&self, s: StressLaunched) -> Result<StressField> {
        let v = self.stream.clone_dtoh(&s.out).map_err(gpu_err)?;
        let cells = s.nc * s.rows;
        Ok(StressField {
            cells_across: s.nc,
            rows: s.rows,
            cell: s.h,
            base_z: s.base_z,
            sxx: v[..cells].to_vec(),
            sxz: v[cells..2 * cells].to_vec(),
            szx: v[2 * cells..3 * cells].to_vec(),
            szz: v[3 * cells..].to_vec(),
        })
    }

    /// The silo's wall contacts, compacted on the GPU in (grain, wall) order.
    pub(super) fn wall_list(&mut self, silo: usize, base_z: f64) -> Result<WallList> {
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

    pub(super) fn download_wall_list(&self, l: &WallList) -> Result<Vec<WallContact>> {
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

    fn profile_launch(&mut self, l: &WallList, height: f64, bin: f64) -> Result<ProfileLaunched> {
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
        Ok(ProfileLaunched { out, nb, bin })
    }

    fn profile_finish(&self, p: ProfileLaunched) -> Result<WallProfile> {
        let v = self.stream.clone_dtoh(&p.out).map_err(gpu_err)?;
        let nb = p.nb;
        Ok(WallProfile {
            bin: p.bin,
            left_normal: v[..nb].to_vec(),
            left_tangential: v[nb..2 * nb].to_vec(),
            right_normal: v[2 * nb..3 * nb].to_vec(),
            right_tangential: v[3 * nb..].to_vec(),
        })
    }

    fn psi6_launch(&mut self, silo: usize) -> Result<CudaSlice<f64>> {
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
        Ok(out)
    }

    fn psi6_finish(&self, out: CudaSlice<f64>) -> Result<Psi6> {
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
        let r = self.range(silo);
        let g0 = r.start;
        let cur = self.rows_dtoh(self.current(), &r, 6)?;
        let len_r = self.rows_dtoh(&self.len, &r, 1)?;
        let used = used_slots(&len_r);
        let ids_r = self.planes_dtoh(&self.ids, &r, used, 1)?;
        let sf_r = self.planes_dtoh(&self.slot_force, &r, used, 2)?;
        let wf_r = self.planes_dtoh(&self.wall_force, &r, 3, 2)?;
        let m = r.len();
        let mut pos = Vec::with_capacity(m);
        let mut radius = Vec::with_capacity(m);
        let mut ids = vec![0u32; m * SLOTS];
        let mut len = vec![0u32; m];
        let mut sf = vec![[0.0; 2]; m * SLOTS];
        let mut wf = vec![[ContactForce::default(); 3]; m];
        for li in 0..m {
            pos.push([cur[6 * li], cur[6 * li + 1]]);
            radius.push(cur[6 * li + 5]);
            len[li] = len_r[li];
            for k in 0..len_r[li] as usize {
                ids[li * SLOTS + k] = ids_r[k * m + li] - g0 as u32;
                sf[li * SLOTS + k] = [sf_r[2 * (k * m + li)], sf_r[2 * (k * m + li) + 1]];
            }
            for w in 0..3 {
                wf[li][w] = ContactForce {
                    f_n: wf_r[2 * (w * m + li)],
                    f_s: wf_r[2 * (w * m + li) + 1],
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

    pub(super) fn reduce(&mut self) -> Result<Vec<f64>> {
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
}
