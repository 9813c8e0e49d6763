//! Observation and download: forces recorded on the device, the contact-resolved measurements
//! reduced on the GPU (measure.cu), and the host path kept as the reference.

use super::*;

/// Where a value of an observation batch lies in the batch's device buffers: in the part
/// copied back (`out`) or in the scratch part after it, which stays on the GPU.
#[derive(Debug, Clone)]
struct At {
    out: bool,
    range: std::ops::Range<usize>,
}

/// One element type's buffer of an observation batch: the lengths of its copied part and its
/// scratch part, as the batch's requests take them.
#[derive(Debug, Default)]
struct Pool {
    out: usize,
    tmp: usize,
}

impl Pool {
    /// `len` values in the copied part (`out`) or the scratch part.
    fn take(&mut self, len: usize, out: bool) -> At {
        let n = if out { &mut self.out } else { &mut self.tmp };
        let range = *n..*n + len;
        *n += len;
        At { out, range }
    }

    /// The index range of `at` in the buffer (the scratch part follows the copied one).
    fn index(&self, at: &At) -> std::ops::Range<usize> {
        let o = if at.out { 0 } else { self.out };
        o + at.range.start..o + at.range.end
    }

    fn len(&self) -> usize {
        self.out + self.tmp
    }
}

/// A silo's wall contacts as `obs_walls` writes them: up to `cap` entries and their count.
#[derive(Debug, Clone)]
struct WallsAt {
    wall: At,
    pos: At,
    normal: At,
    tangential: At,
    count: At,
}

/// A planned stress field: its output (σxx, σxz, σzx, σzz planes) and shape.
#[derive(Debug, Clone)]
struct StressAt {
    out: At,
    nc: usize,
    rows: usize,
    h: f64,
    base_z: f64,
    branch: bool,
}

/// A planned wall profile: its output (four planes of `nb` bins).
#[derive(Debug, Clone)]
struct ProfileAt {
    out: At,
    nb: usize,
    bin: f64,
}

/// A planned ψ6: the per-grain parts (scratch) and the five sums.
#[derive(Debug, Clone)]
struct Psi6At {
    part: At,
    out: At,
}

/// One request of an observation batch ([`CudaEnsemble::observe_many`]): taken on the host
/// path, or its scalars read and its measurements placed in the batch's buffers.
enum Planned {
    /// Taken on the host path (the full contact list, fine stress cells, an empty silo).
    Host,
    /// The scalars, and where the measurements go.
    Gpu(Box<OnGpu>),
}

/// The scalars of a planned observation, and where its measurements lie.
struct OnGpu {
    silo: usize,
    o: Observation,
    stress: Option<StressAt>,
    walls: Option<WallsAt>,
    profile: Option<ProfileAt>,
    psi6: Option<Psi6At>,
}

/// An observation batch's buffers on the GPU: doubles and ints, each with its copied part
/// first.
struct Buffers {
    f: CudaSlice<f64>,
    i: CudaSlice<i32>,
    fp: Pool,
    ip: Pool,
}

impl Buffers {
    fn f(&self, at: &At) -> cudarc::driver::CudaView<'_, f64> {
        self.f.slice(self.fp.index(at))
    }
    fn i(&self, at: &At) -> cudarc::driver::CudaView<'_, i32> {
        self.i.slice(self.ip.index(at))
    }
}

/// A planned observation completed from the batch's copied values (`host`: the doubles and
/// ints of the buffers' copied parts).
fn finish(g: OnGpu, req: &ObserveRequest, host: Option<&(Vec<f64>, Vec<i32>)>) -> Observation {
    let OnGpu {
        silo: _,
        mut o,
        stress,
        walls,
        profile,
        psi6,
    } = g;
    let (f, i): (&[f64], &[i32]) = host.map_or((&[], &[]), |(f, i)| (f, i));
    // Copied values lie at their `range` (the copied part starts each buffer).
    let fv = |at: &At| &f[at.range.clone()];
    if let Some(s) = stress {
        let v = fv(&s.out);
        let cells = s.nc * s.rows;
        o.stress = Some(StressField {
            cells_across: s.nc,
            rows: s.rows,
            cell: s.h,
            base_z: s.base_z,
            sxx: v[..cells].to_vec(),
            sxz: v[cells..2 * cells].to_vec(),
            szx: v[2 * cells..3 * cells].to_vec(),
            szz: v[3 * cells..].to_vec(),
        });
    }
    if let Some(p) = profile {
        let (v, nb) = (fv(&p.out), p.nb);
        o.wall_profile = Some(WallProfile {
            bin: p.bin,
            left_normal: v[..nb].to_vec(),
            left_tangential: v[nb..2 * nb].to_vec(),
            right_normal: v[2 * nb..3 * nb].to_vec(),
            right_tangential: v[3 * nb..].to_vec(),
        });
    }
    if let (Some(w), true) = (walls, req.wall_contacts) {
        let count = (i[w.count.range.start].max(0) as usize).min(w.wall.range.len());
        let (wall, pos) = (&i[w.wall.range.clone()], fv(&w.pos));
        let (normal, tangential) = (fv(&w.normal), fv(&w.tangential));
        o.wall_contacts = Some(
            (0..count)
                .map(|k| WallContact {
                    wall: wall[k] as u8,
                    position: pos[k],
                    normal: normal[k],
                    tangential: tangential[k],
                })
                .collect(),
        );
    }
    if let Some(p) = psi6 {
        let v = fv(&p.out);
        let count = v[2] as usize;
        o.psi6 = Some(Psi6 {
            global: if count > 0 {
                v[0].hypot(v[1]) / count as f64
            } else {
                0.0
            },
            local: if v[4] > 0.0 { v[3] / v[4] } else { 0.0 },
            contacts: count,
        });
    }
    o
}

/// The list slots some grain uses, of lists of lengths `len`: only those are copied back.
fn used_slots(len: &[u32]) -> usize {
    len.iter()
        .map(|&l| l as usize)
        .max()
        .unwrap_or(0)
        .min(SLOTS)
}

/// A silo's rows as copied back for a download: grain-major arrays of its `m` grains, and
/// plane-major ones (`ids`, `zeta`: its used list slots; `wall`: three walls) of `m` a plane.
#[derive(Clone, Copy)]
struct Rows<'a> {
    cur: &'a [f64],
    vel: &'a [f64],
    acc: &'a [f64],
    theta: &'a [f64],
    mass: &'a [f64],
    inertia: &'a [f64],
    len: &'a [u32],
    ids: &'a [u32],
    zeta: &'a [f64],
    wall: &'a [f64],
}

/// Ranges of device arrays to be copied back one after another into one host vector: each
/// range on its own (a copy each, every one waiting for the card), or gathered on the GPU into
/// one staging buffer first and copied back at once ([`Gather::fetch`]'s `packed`; a
/// download's under SILO_CUDA_DOWNLOAD=packed).
struct Gather<'a, T> {
    parts: Vec<(&'a CudaSlice<T>, std::ops::Range<usize>)>,
    len: usize,
}

impl<T> Default for Gather<'_, T> {
    fn default() -> Self {
        Gather {
            parts: Vec::new(),
            len: 0,
        }
    }
}

impl<'a, T> Gather<'a, T>
where
    T: cudarc::driver::DeviceRepr + cudarc::driver::ValidAsZeroBits + Default + Clone,
{
    /// `s[range]`; where it will lie in the copied-back values.
    fn add(
        &mut self,
        s: &'a CudaSlice<T>,
        range: std::ops::Range<usize>,
    ) -> std::ops::Range<usize> {
        let at = self.len..self.len + range.len();
        self.len += range.len();
        if !range.is_empty() {
            self.parts.push((s, range));
        }
        at
    }

    /// Rows `r` (of `width` values each) of a grain-major array.
    fn rows(
        &mut self,
        s: &'a CudaSlice<T>,
        r: &std::ops::Range<usize>,
        width: usize,
    ) -> std::ops::Range<usize> {
        self.add(s, width * r.start..width * r.end)
    }

    /// Grains `r` of the first `planes` planes of a plane-major array of `n` grains a plane
    /// (entry `k·n·width + i·width + c` for plane k, grain i), plane after plane: the silo's
    /// part of the lists, histories and recorded forces, not the whole ensemble's.
    fn planes(
        &mut self,
        s: &'a CudaSlice<T>,
        r: &std::ops::Range<usize>,
        planes: usize,
        width: usize,
        n: usize,
    ) -> std::ops::Range<usize> {
        let start = self.len;
        for k in 0..planes {
            let at = k * n;
            self.rows(s, &(at + r.start..at + r.end), width);
        }
        start..self.len
    }

    /// The values of every range, in the order added: each range copied into its place
    /// (`packed` false), or all gathered by device-to-device copies into a staging buffer and
    /// copied back in one copy.
    fn fetch(self, stream: &Arc<CudaStream>, packed: bool) -> Result<Vec<T>> {
        if self.len == 0 {
            return Ok(Vec::new());
        }
        if !packed {
            let mut out = vec![T::default(); self.len];
            let mut at = 0;
            for (s, range) in self.parts {
                let k = range.len();
                stream
                    .memcpy_dtoh(&s.slice(range), &mut out[at..at + k])
                    .map_err(gpu_err)?;
                at += k;
            }
            return Ok(out);
        }
        let mut staging = stream.alloc_zeros::<T>(self.len).map_err(gpu_err)?;
        let mut at = 0;
        for (s, range) in self.parts {
            let k = range.len();
            stream
                .memcpy_dtod(&s.slice(range), &mut staging.slice_mut(at..at + k))
                .map_err(gpu_err)?;
            at += k;
        }
        stream.clone_dtoh(&staging).map_err(gpu_err)
    }
}

impl CudaEnsemble {
    /// Copies rows `r` (of `width` values each) of a grain-major array to the host.
    fn rows_dtoh<T>(
        &self,
        s: &CudaSlice<T>,
        r: &std::ops::Range<usize>,
        width: usize,
    ) -> Result<Vec<T>>
    where
        T: cudarc::driver::DeviceRepr + cudarc::driver::ValidAsZeroBits + Default + Clone,
    {
        let mut g = Gather::default();
        g.rows(s, r, width);
        g.fetch(&self.stream, false)
    }

    /// Copies grains `r` of the first `planes` planes of a plane-major array to the host, plane
    /// after plane ([`Gather::planes`]).
    fn planes_dtoh<T>(
        &self,
        s: &CudaSlice<T>,
        r: &std::ops::Range<usize>,
        planes: usize,
        width: usize,
    ) -> Result<Vec<T>>
    where
        T: cudarc::driver::DeviceRepr + cudarc::driver::ValidAsZeroBits + Default + Clone,
    {
        let mut g = Gather::default();
        g.planes(s, r, planes, width, self.n);
        g.fetch(&self.stream, false)
    }

    /// Downloads one silo's full state (only its grains are copied, and only the list slots
    /// they use). Its list lengths first; then the rest either array by array and plane by plane
    /// (about 30 copies, each waiting for the card), or under SILO_CUDA_DOWNLOAD=packed gathered
    /// on the GPU into two staging buffers (device-to-device copies, queued without waiting)
    /// and copied back in two copies. The same values either way.
    pub fn download(&self, silo: usize) -> Result<Snapshot> {
        self.download_with(silo, self.packed_download)
    }

    /// [`CudaEnsemble::download`] gathered on the GPU first (`packed`) or not, whatever
    /// SILO_CUDA_DOWNLOAD says (the two are tested against each other).
    pub fn download_with(&self, silo: usize, packed: bool) -> Result<Snapshot> {
        if silo >= self.params.len() {
            return Err(DemError::InvalidParameter {
                name: "silo",
                value: silo as f64,
                reason: format!("the ensemble has {} silos", self.params.len()),
            });
        }
        let r = self.range(silo);
        let len = self.rows_dtoh(&self.len, &r, 1)?;
        let used = used_slots(&len);
        let (mut gf, mut gu) = (Gather::default(), Gather::default());
        let at = [
            gf.rows(self.current(), &r, 6),
            gf.rows(&self.vel, &r, 3),
            gf.rows(&self.acc, &r, 3),
            gf.rows(&self.theta, &r, 1),
            gf.rows(&self.mass, &r, 1),
            gf.rows(&self.inertia, &r, 1),
            gf.planes(&self.zeta, &r, used, 1, self.n),
            gf.planes(&self.wall_zeta, &r, 3, 1, self.n),
        ];
        let ids_at = gu.planes(&self.ids, &r, used, 1, self.n);
        let f = gf.fetch(&self.stream, packed)?;
        let u = gu.fetch(&self.stream, packed)?;
        let [cur, vel, acc, theta, mass, inertia, zeta, wall] = at.map(|a| &f[a]);
        let rows = Rows {
            cur,
            vel,
            acc,
            theta,
            mass,
            inertia,
            len: &len,
            ids: &u[ids_at],
            zeta,
            wall,
        };
        Ok(self.snapshot_of(silo, &rows))
    }

    /// A silo's snapshot from its copied rows.
    fn snapshot_of(&self, silo: usize, rows: &Rows) -> Snapshot {
        let (cur, vel, acc, theta) = (rows.cur, rows.vel, rows.acc, rows.theta);
        let (mass, inertia, len) = (rows.mass, rows.inertia, rows.len);
        let (ids, zeta, wall) = (rows.ids, rows.zeta, rows.wall);
        let m = len.len();
        let mut g = GrainState::default();
        let mut h = ContactHistory::default();
        for li in 0..m {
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
        }
        let g0 = self.range(silo).start;
        for li in 0..m {
            let i = g0 + li;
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
        Snapshot {
            step,
            time: step as f64 * self.dt,
            base: self.bases[silo],
            grains: g,
            history: h,
        }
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
        let mut got = self.observe_many(&[(silo, req.clone())]);
        got.pop().unwrap_or_else(|| {
            Err(DemError::Backend {
                backend: "cuda",
                message: "an observation returned no result".into(),
            })
        })
    }

    /// [`CudaEnsemble::observe`] of each request (silo, what), in their order, as one batch:
    /// the scalars of every silo from one reduction; the measurements' outputs placed in one
    /// buffer of doubles and one of ints (two allocations for the whole batch); their kernels
    /// launched on up to `observe_streams` streams at once (a lone silo's measurement kernels
    /// are small grids: a few dozen blocks for a stress field), every one before any result is
    /// copied back; then the outputs copied back in two copies, so the host waits for the card
    /// once. Each result is the same as that request observed alone, bit for bit.
    pub fn observe_many(&mut self, reqs: &[(usize, ObserveRequest)]) -> Vec<Result<Observation>> {
        let mut fp = Pool::default();
        let mut ip = Pool::default();
        let planned: Vec<Result<Planned>> = reqs
            .iter()
            .map(|(silo, req)| self.observe_plan(*silo, req, &mut fp, &mut ip))
            .collect();
        let host = match self.observe_run(&planned, fp, ip) {
            Ok(h) => h,
            Err(e) => {
                let msg = e.to_string();
                return reqs
                    .iter()
                    .map(|_| {
                        Err(DemError::Backend {
                            backend: "cuda",
                            message: msg.clone(),
                        })
                    })
                    .collect();
            }
        };
        reqs.iter()
            .zip(planned)
            .map(|((silo, req), p)| match p? {
                Planned::Host => self.observe_host(*silo, req),
                Planned::Gpu(g) => Ok(finish(*g, req, host.as_ref())),
            })
            .collect()
    }

    /// The first pass over a request: its scalars, and its measurements' places in the batch's
    /// pools (nothing launched but the scalars' reduction, which every request shares).
    fn observe_plan(
        &mut self,
        silo: usize,
        req: &ObserveRequest,
        fp: &mut Pool,
        ip: &mut Pool,
    ) -> Result<Planned> {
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
        let m = self.range(silo).len();
        if req.contacts || fine || m == 0 {
            return Ok(Planned::Host);
        }
        let o = self.observe_scalars(silo)?;
        let stress = req.stress.map(|(nc, assignment)| {
            let nc = nc.max(1);
            let h = self.models[silo].width / nc as f64;
            let rows = ((o.column_height / h).ceil() as usize).max(1);
            StressAt {
                out: fp.take(4 * nc * rows, true),
                nc,
                rows,
                h,
                base_z: o.base_z,
                branch: matches!(assignment, StressAssignment::Branch),
            }
        });
        // The wall list is copied back only where the contacts are asked for; a profile
        // alone reads it on the GPU.
        let walls = (req.wall_profile.is_some() || req.wall_contacts).then(|| {
            let (cap, out) = (3 * m, req.wall_contacts);
            WallsAt {
                wall: ip.take(cap, out),
                pos: fp.take(cap, out),
                normal: fp.take(cap, out),
                tangential: fp.take(cap, out),
                count: ip.take(1, out),
            }
        });
        let profile = req.wall_profile.map(|bin| {
            let nb = ((o.column_height / bin).ceil() as usize).max(1);
            ProfileAt {
                out: fp.take(4 * nb, true),
                nb,
                bin,
            }
        });
        let psi6 = req.psi6.then(|| Psi6At {
            part: fp.take(5 * m, false),
            out: fp.take(5, true),
        });
        Ok(Planned::Gpu(Box::new(OnGpu {
            silo,
            o,
            stress,
            walls,
            profile,
            psi6,
        })))
    }

    /// The second pass: the batch's two buffers allocated (zeroed), every planned measurement's
    /// kernels launched, and the copied parts brought back (None: nothing was planned).
    fn observe_run(
        &mut self,
        planned: &[Result<Planned>],
        fp: Pool,
        ip: Pool,
    ) -> Result<Option<(Vec<f64>, Vec<i32>)>> {
        if fp.len() == 0 && ip.len() == 0 {
            return Ok(None);
        }
        let b = Buffers {
            f: self
                .stream
                .alloc_zeros::<f64>(fp.len().max(1))
                .map_err(gpu_err)?,
            i: self
                .stream
                .alloc_zeros::<i32>(ip.len().max(1))
                .map_err(gpu_err)?,
            fp,
            ip,
        };
        // Each measurement a chain of kernels on one stream, the chains spread over the
        // streams round the table; the side streams start after the buffers are zeroed, and
        // the ensemble's stream waits for every one of them before it copies back.
        let streams = self.observe_streams()?;
        let mut next = 0usize;
        let mut pick = || {
            let s = streams[next % streams.len()].clone();
            next += 1;
            s
        };
        for p in planned {
            let Ok(Planned::Gpu(g)) = p else { continue };
            let silo = g.silo;
            if let Some(s) = &g.stress {
                self.stress_launch(&pick(), &b, silo, s)?;
            }
            if let Some(w) = &g.walls {
                let st = pick();
                self.walls_launch(&st, &b, silo, g.o.base_z, w)?;
                if let Some(pr) = &g.profile {
                    self.profile_launch(&st, &b, w, pr)?;
                }
            }
            if let Some(ps) = &g.psi6 {
                self.psi6_launch(&pick(), &b, silo, ps)?;
            }
        }
        for s in streams
            .iter()
            .take(next)
            .filter(|s| !Arc::ptr_eq(s, &self.stream))
        {
            self.stream.join(s).map_err(gpu_err)?;
        }
        let f = match b.fp.out {
            0 => Vec::new(),
            k => self.stream.clone_dtoh(&b.f.slice(..k)).map_err(gpu_err)?,
        };
        let i = match b.ip.out {
            0 => Vec::new(),
            k => self.stream.clone_dtoh(&b.i.slice(..k)).map_err(gpu_err)?,
        };
        Ok(Some((f, i)))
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

    /// The streams an observation batch's measurements are launched on: the ensemble's own
    /// (`observe_streams` = 1), or that many side streams, each made to wait for the work
    /// queued so far on the ensemble's stream (created once, at the first batch).
    fn observe_streams(&mut self) -> Result<Vec<Arc<CudaStream>>> {
        if self.observe_streams <= 1 {
            return Ok(vec![self.stream.clone()]);
        }
        while self.side.len() < self.observe_streams {
            let s = self.stream.fork().map_err(gpu_err)?;
            self.side.push(s);
        }
        let ready = self.stream.record_event(None).map_err(gpu_err)?;
        for s in &self.side {
            s.wait(&ready).map_err(gpu_err)?;
        }
        Ok(self.side.clone())
    }

    fn stress_launch(
        &self,
        st: &Arc<CudaStream>,
        bufs: &Buffers,
        silo: usize,
        s: &StressAt,
    ) -> Result<()> {
        let width = self.models[silo].width;
        let r = self.range(silo);
        let (g0, m, n) = (r.start as i32, r.len() as i32, self.n as i32);
        let (nc, rows) = (s.nc as i32, s.rows as i32);
        let branch = s.branch as i32;
        let reach = 2.0 * self.models[silo].radius_max;
        let out = bufs.f(&s.out);
        let mut b = st.launch_builder(&self.k.stress);
        b.arg(&g0).arg(&m).arg(&n).arg(self.current());
        b.arg(&self.ids)
            .arg(&self.len)
            .arg(&self.slot_force)
            .arg(&self.wall_force);
        b.arg(&width).arg(&s.base_z).arg(&s.h).arg(&nc).arg(&rows);
        b.arg(&branch).arg(&reach).arg(&out);
        let cfg = LaunchConfig {
            grid_dim: (s.rows as u32, 1, 1),
            block_dim: (256, 1, 1),
            shared_mem_bytes: 0,
        };
        // SAFETY: argument list matches obs_stress's signature; `out` holds 4 × nc × rows
        // zeroed doubles, one block per row, 256 threads (a multiple of 32, ≤ the kernel's
        // 1024-entry list). The state it reads was written before `st` was made to wait.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(())
    }

    /// The silo's wall contacts, compacted on the GPU in (grain, wall) order.
    fn walls_launch(
        &self,
        st: &Arc<CudaStream>,
        bufs: &Buffers,
        silo: usize,
        base_z: f64,
        w: &WallsAt,
    ) -> Result<()> {
        let r = self.range(silo);
        let (g0, m, n) = (r.start as i32, r.len() as i32, self.n as i32);
        let (wall, count) = (bufs.i(&w.wall), bufs.i(&w.count));
        let (pos, normal, tangential) = (bufs.f(&w.pos), bufs.f(&w.normal), bufs.f(&w.tangential));
        let mut b = st.launch_builder(&self.k.walls);
        b.arg(&g0).arg(&m).arg(&n).arg(self.current());
        b.arg(&self.wall_force).arg(&base_z);
        b.arg(&wall)
            .arg(&pos)
            .arg(&normal)
            .arg(&tangential)
            .arg(&count);
        let cfg = grid(1024, 1024);
        // SAFETY: argument list matches obs_walls's signature; the lists hold 3m entries.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(())
    }

    /// The wall profile from the wall list `w` (on the same stream, after it).
    fn profile_launch(
        &self,
        st: &Arc<CudaStream>,
        bufs: &Buffers,
        w: &WallsAt,
        p: &ProfileAt,
    ) -> Result<()> {
        let nb = p.nb as i32;
        let (wall, count) = (bufs.i(&w.wall), bufs.i(&w.count));
        let (pos, normal, tangential) = (bufs.f(&w.pos), bufs.f(&w.normal), bufs.f(&w.tangential));
        let out = bufs.f(&p.out);
        let mut b = st.launch_builder(&self.k.profile);
        b.arg(&count)
            .arg(&wall)
            .arg(&pos)
            .arg(&normal)
            .arg(&tangential);
        b.arg(&p.bin).arg(&nb).arg(&out);
        let cfg = grid(p.nb, 128);
        // SAFETY: argument list matches obs_profile's signature; `out` holds 4 × nb.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(())
    }

    fn psi6_launch(
        &self,
        st: &Arc<CudaStream>,
        bufs: &Buffers,
        silo: usize,
        p: &Psi6At,
    ) -> Result<()> {
        let r = self.range(silo);
        let (g0, m, n) = (r.start as i32, r.len() as i32, self.n as i32);
        let (part, out) = (bufs.f(&p.part), bufs.f(&p.out));
        let mut b = st.launch_builder(&self.k.psi6_grain);
        b.arg(&g0).arg(&m).arg(&n).arg(self.current());
        b.arg(&self.ids)
            .arg(&self.len)
            .arg(&self.slot_force)
            .arg(&part);
        let cfg = grid(m as usize, 128);
        // SAFETY: argument list matches obs_psi6_grain's signature; `part` holds 5m.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        let mut b = st.launch_builder(&self.k.psi6_sum);
        b.arg(&m).arg(&part).arg(&out);
        let cfg = grid(256, 256);
        // SAFETY: obs_psi6_sum(int, const double*, double*), one block of 256; `out` holds 5.
        unsafe { b.launch(cfg) }.map_err(gpu_err)?;
        Ok(())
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A batch's pools put every copied value before the scratch, each request's values where
    /// it took them, and `finish` reads each measurement back from its own place.
    #[test]
    fn a_batch_reads_each_measurement_from_its_own_place() {
        let (mut fp, mut ip) = (Pool::default(), Pool::default());
        // Request 1: a stress field of 2 × 1 cells, a profile alone (its wall list scratch),
        // ψ6. Request 2: wall contacts (copied) of a silo of 2 grains.
        let s1 = StressAt {
            out: fp.take(8, true),
            nc: 2,
            rows: 1,
            h: 0.5,
            base_z: 1.0,
            branch: true,
        };
        let w1 = WallsAt {
            wall: ip.take(6, false),
            pos: fp.take(6, false),
            normal: fp.take(6, false),
            tangential: fp.take(6, false),
            count: ip.take(1, false),
        };
        let p1 = ProfileAt {
            out: fp.take(4, true),
            nb: 1,
            bin: 1.0,
        };
        let q1 = Psi6At {
            part: fp.take(10, false),
            out: fp.take(5, true),
        };
        let w2 = WallsAt {
            wall: ip.take(6, true),
            pos: fp.take(6, true),
            normal: fp.take(6, true),
            tangential: fp.take(6, true),
            count: ip.take(1, true),
        };
        assert_eq!((fp.out, fp.tmp, ip.out, ip.tmp), (35, 28, 7, 7));
        // Copied values first, in the order taken; scratch after all of them.
        assert_eq!(fp.index(&s1.out), 0..8);
        assert_eq!(fp.index(&p1.out), 8..12);
        assert_eq!(fp.index(&q1.out), 12..17);
        assert_eq!(fp.index(&w2.pos), 17..23);
        assert_eq!(fp.index(&w1.pos), 35..41);
        assert_eq!(fp.index(&q1.part), 53..63);
        assert_eq!(ip.index(&w1.wall), 7..13);
        assert_eq!(ip.index(&w2.count), 6..7);
        assert_eq!(fp.len(), 63);

        // The copied parts as the GPU would return them: value k is k (doubles); two wall
        // contacts of request 2 (walls 2 and 0).
        let f: Vec<f64> = (0..fp.out).map(|k| k as f64).collect();
        let mut i = vec![0i32; ip.out];
        i[0] = 2;
        i[6] = 2;
        let host = (f, i);
        let scalars = Observation {
            step: 7,
            column_height: 0.5,
            ..Default::default()
        };
        let all = ObserveRequest {
            stress: Some((2, StressAssignment::Branch)),
            wall_profile: Some(1.0),
            wall_contacts: false,
            psi6: true,
            contacts: false,
        };
        let o = finish(
            OnGpu {
                silo: 0,
                o: scalars.clone(),
                stress: Some(s1),
                walls: Some(w1),
                profile: Some(p1),
                psi6: Some(q1),
            },
            &all,
            Some(&host),
        );
        let st = o.stress.unwrap();
        assert_eq!(
            (st.cells_across, st.rows, st.cell, st.base_z),
            (2, 1, 0.5, 1.0)
        );
        assert_eq!(
            (st.sxx, st.sxz, st.szx, st.szz),
            (
                vec![0.0, 1.0],
                vec![2.0, 3.0],
                vec![4.0, 5.0],
                vec![6.0, 7.0]
            )
        );
        let pr = o.wall_profile.unwrap();
        assert_eq!(
            (
                pr.left_normal,
                pr.left_tangential,
                pr.right_normal,
                pr.right_tangential
            ),
            (vec![8.0], vec![9.0], vec![10.0], vec![11.0])
        );
        // ψ6 from (Σcos, Σsin, pairs, Σlocal, grains) = (12, 13, 14, 15, 16).
        let q = o.psi6.unwrap();
        assert_eq!(q.contacts, 14);
        assert_eq!(q.global, 12f64.hypot(13.0) / 14.0);
        assert_eq!(q.local, 15.0 / 16.0);
        assert!(o.wall_contacts.is_none(), "the contacts were not asked for");
        assert_eq!(o.step, 7);

        let contacts = ObserveRequest {
            wall_contacts: true,
            ..Default::default()
        };
        let o = finish(
            OnGpu {
                silo: 1,
                o: scalars,
                stress: None,
                walls: Some(w2),
                profile: None,
                psi6: None,
            },
            &contacts,
            Some(&host),
        );
        let wc = o.wall_contacts.unwrap();
        assert_eq!(wc.len(), 2);
        assert_eq!(
            (wc[0].wall, wc[0].position, wc[0].normal, wc[0].tangential),
            (2, 17.0, 23.0, 29.0)
        );
        assert_eq!(
            (wc[1].wall, wc[1].position, wc[1].normal, wc[1].tangential),
            (0, 18.0, 24.0, 30.0)
        );
    }
}
