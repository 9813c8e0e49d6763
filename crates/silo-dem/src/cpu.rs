//! The reference CPU backend: per-field arrays and two passes per step with rayon over fixed
//! chunks of grains: a pair pass, where each grain pair is evaluated once by its lower index
//! (its owner), and a fused pass, where each grain sums its pair records in slot order, adds
//! its walls, applies the corrector and predicts the next step. No atomics, so trajectories are
//! bitwise identical at any thread count, and bitwise those of the both-sides evaluation the
//! CUDA kernels use (kept here as the reference path). No allocation in the step loop except at
//! the (rare) neighbour-list rebuilds' first use.

use crate::backend::Backend;
use crate::contact::{ContactForce, Wall, grain_contact, wall_contact};
use crate::error::{DemError, Result};
use crate::integrator::{correct, predict, predicted};
use crate::measure::{ContactFrame, Observation, ObserveRequest};
use crate::neighbor::{CHUNK, NeighborList, SLOTS};
use crate::params::Model;
use crate::state::{BaseMotion, ContactHistory, GrainState, Snapshot};
use rayon::prelude::*;
use std::sync::Arc;

/// The CPU backend for one silo.
pub struct CpuBackend {
    model: Model,
    pool: Arc<rayon::ThreadPool>,
    threads: usize,
    step: u64,
    base: BaseMotion,
    /// Centres (x, z) [cm].
    pos: Vec<[f64; 2]>,
    theta: Vec<f64>,
    /// (v_x, v_z, ω) at the current time.
    vel: Vec<[f64; 3]>,
    /// (a_x, a_z, α) at the current time.
    acc: Vec<[f64; 3]>,
    /// The predictor of the next step (eq. 8), packed per grain for the neighbour gather:
    /// (x, z, v_px, v_pz, ω_p, R) at t+dt.
    pred: Vec<[f64; 6]>,
    /// Write buffer for the predictor of the step after (scratch between steps).
    pred_next: Vec<[f64; 6]>,
    /// Scratch centres for list builds.
    build_pos: Vec<[f64; 2]>,
    /// The neighbour list must be rebuilt before the next step.
    rebuild_pending: bool,
    radius: Vec<f64>,
    mass: Vec<f64>,
    inertia: Vec<f64>,
    inv_mass: Vec<f64>,
    inv_inertia: Vec<f64>,
    nl: NeighborList,
    /// ζ of each grain's contact with (left, right, base) [cm].
    wall_zeta: Vec<[f64; 3]>,
    /// Contact forces of the last recorded evaluation.
    slot_force: Vec<[f64; 2]>,
    wall_force: Vec<[ContactForce; 3]>,
    /// Whether `slot_force`/`wall_force` describe the current state.
    recorded: bool,
    /// Per slot, the contact of the pair as its owner evaluated it this step (valid for the
    /// owned slots `lower..len` of each grain).
    pair: Vec<PairRecord>,
    /// Only the owners' copies of pair ζ have been advanced since the partners' were synced.
    partner_history_stale: bool,
    /// Evaluate every pair from both sides in one pass (the reference path) instead of once
    /// per pair.
    reference_gather: bool,
}

/// Read-only inputs of the force pass.
struct ForceInputs<'a> {
    model: &'a Model,
    /// Per grain (x, z, v_x, v_z, ω, R) at the evaluation time.
    pred: &'a [[f64; 6]],
    ids: &'a [u32],
    len: &'a [u32],
    base_z: f64,
    base_v: f64,
    /// Time increment for the history (dt when stepping, 0 for a record-only evaluation).
    dt_hist: f64,
}

impl ForceInputs<'_> {
    /// Total force and torque on grain `i` (F_x, F_z, τ): its grain contacts in slot order,
    /// then left wall, right wall, base. Mirrors `grain_forces` in the CUDA kernels.
    #[inline(always)]
    fn grain<const STEP: bool, const RECORD: bool>(
        &self,
        i: usize,
        zeta: &mut [f64],
        wall_zeta: &mut [f64; 3],
        slot_force: &mut [[f64; 2]],
        wall_force: &mut [ContactForce; 3],
    ) -> [f64; 3] {
        let p = self.pred[i];
        let ri = p[5];
        let (mut fx, mut fz, mut tq) = (0.0, 0.0, 0.0);
        let l = self.len[i] as usize;
        let ids = &self.ids[i * SLOTS..i * SLOTS + l];
        for (s, &j) in ids.iter().enumerate() {
            let mut z = zeta[s];
            match self.pair_contact(&p, &self.pred[j as usize], &mut z) {
                Some((c, nx, nz)) => {
                    let [cfx, cfz] = force_along(c, nx, nz);
                    fx += cfx;
                    fz += cfz;
                    tq += ri * c.f_s;
                    if RECORD {
                        slot_force[s] = [cfx, cfz];
                    }
                }
                None => {
                    z = 0.0; // the contact opened: its history is forgotten
                    if RECORD {
                        slot_force[s] = [0.0, 0.0];
                    }
                }
            }
            if STEP {
                zeta[s] = z;
            }
        }
        self.walls::<STEP, RECORD>(p, [fx, fz, tq], wall_zeta, wall_force)
    }

    /// The contact of the grain with gather record `p` with its partner `q`, seen from p's
    /// side (`contact::grain_contact`), advancing `z`.
    #[inline(always)]
    fn pair_contact(
        &self,
        p: &[f64; 6],
        q: &[f64; 6],
        z: &mut f64,
    ) -> Option<(ContactForce, f64, f64)> {
        let m = self.model;
        grain_contact(
            &m.law,
            m.mu,
            self.dt_hist,
            q[0] - p[0],
            q[1] - p[1],
            p[2] - q[2],
            p[3] - q[3],
            p[4],
            q[4],
            p[5],
            q[5],
            z,
        )
    }

    /// Adds the three wall contacts of a grain with gather record `p` to its grain-contact
    /// sum `f`: left wall, right wall, base, in that order.
    #[inline(always)]
    fn walls<const STEP: bool, const RECORD: bool>(
        &self,
        p: [f64; 6],
        f: [f64; 3],
        wall_zeta: &mut [f64; 3],
        wall_force: &mut [ContactForce; 3],
    ) -> [f64; 3] {
        let m = self.model;
        let law = &m.law;
        let v = [p[2], p[3], p[4]];
        let ri = p[5];
        let [mut fx, mut fz, mut tq] = f;
        let gaps = [p[0], m.width - p[0], p[1] - self.base_z];
        // Most grains touch no wall: the same test as `wall_contact`'s (ξ = R − gap ≤ 0),
        // without the rest of its work.
        if ri - gaps[0] <= 0.0 && ri - gaps[1] <= 0.0 && ri - gaps[2] <= 0.0 {
            if STEP {
                *wall_zeta = [0.0; 3];
            }
            if RECORD {
                *wall_force = [ContactForce::default(); 3];
            }
            return f;
        }
        // Walls: (gap, v·n − v_wall·n, v·t − v_wall·t) with n the outward normal.
        let walls = [
            (Wall::Left, gaps[0], -v[0], -v[1]),
            (Wall::Right, gaps[1], v[0], v[1]),
            (Wall::Base, gaps[2], -(v[1] - self.base_v), v[0]),
        ];
        for (w, gap, vn, vt) in walls {
            let k = w as usize;
            let mut z = wall_zeta[k];
            let c = match wall_contact(law, m.mu_w, self.dt_hist, gap, vn, vt, v[2], ri, &mut z) {
                Some(c) => {
                    let (wx, wz) = crate::contact::wall_force_vector(w, c);
                    fx += wx;
                    fz += wz;
                    tq += ri * c.f_s;
                    c
                }
                None => {
                    z = 0.0;
                    ContactForce::default()
                }
            };
            if STEP {
                wall_zeta[k] = z;
            }
            if RECORD {
                wall_force[k] = c;
            }
        }
        [fx, fz, tq]
    }

    /// Evaluates the pairs grain `i` owns (its partners of higher index, slots `lower..len`)
    /// once, advancing their ζ (i's copy), and stores for each the force on i, the force on
    /// its partner and f_s ([`PairRecord`]; zeros for a pair not in contact).
    #[inline(always)]
    fn owned_pairs(
        &self,
        i: usize,
        lower: usize,
        zeta: &mut [f64],
        pair_at: &[u32],
        records: &mut [PairRecord],
        records_from: usize,
    ) {
        let p = self.pred[i];
        let l = (self.len[i] as usize).min(SLOTS);
        let ids = &self.ids[i * SLOTS..i * SLOTS + l];
        for ((&j, z), &at) in ids.iter().zip(zeta.iter_mut()).zip(pair_at).skip(lower) {
            records[at as usize - records_from] =
                match self.pair_contact(&p, &self.pred[j as usize], z) {
                    // n from i to j for i, and the exactly negated n for j: what j's own
                    // evaluation computes.
                    Some((c, nx, nz)) => PairRecord {
                        own: force_along(c, nx, nz),
                        partner: force_along(c, -nx, -nz),
                        f_s: c.f_s,
                    },
                    None => {
                        *z = 0.0; // the contact opened: its history is forgotten
                        PairRecord::default()
                    }
                };
        }
    }

    /// Total force and torque on grain `i` from the pair records of the pass before (each
    /// pair evaluated once by its owner) and its walls: bitwise what [`ForceInputs::grain`]
    /// gives. The records hold the forces each member's own evaluation computes (the law is
    /// symmetric bitwise, `contact::pair_is_symmetric_bitwise`), summed here in slot order;
    /// a pair out of contact adds +0.0, which changes no sum (a sum that starts at +0.0 is
    /// never −0.0).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn gather<const RECORD: bool>(
        &self,
        i: usize,
        records: &[PairRecord],
        nl_lower: &[u32],
        pair_at: &[u32],
        wall_zeta: &mut [f64; 3],
        slot_force: &mut [[f64; 2]],
        wall_force: &mut [ContactForce; 3],
    ) -> [f64; 3] {
        let p = self.pred[i];
        let ri = p[5];
        let (mut fx, mut fz, mut tq) = (0.0, 0.0, 0.0);
        let l = (self.len[i] as usize).min(SLOTS);
        let lower = (nl_lower[i] as usize).min(l);
        let at = &pair_at[i * SLOTS..i * SLOTS + l];
        // Partners of lower index own the pair: i takes the partner's side of the record.
        for (s, &a) in at[..lower].iter().enumerate() {
            let r = &records[a as usize];
            fx += r.partner[0];
            fz += r.partner[1];
            tq += ri * r.f_s;
            if RECORD {
                slot_force[s] = r.partner;
            }
        }
        // Partners of higher index: i's own records.
        for (s, &a) in at.iter().enumerate().skip(lower) {
            let r = &records[a as usize];
            fx += r.own[0];
            fz += r.own[1];
            tq += ri * r.f_s;
            if RECORD {
                slot_force[s] = r.own;
            }
        }
        self.walls::<true, RECORD>(p, [fx, fz, tq], wall_zeta, wall_force)
    }
}

/// The force (F_x, F_z) [dyn] of a contact on the member whose unit normal towards the other
/// is (n_x, n_z): F = −f_n n + f_s t, t = (−n_z, n_x).
#[inline(always)]
fn force_along(c: ContactForce, nx: f64, nz: f64) -> [f64; 2] {
    [-c.f_n * nx - c.f_s * nz, -c.f_n * nz + c.f_s * nx]
}

/// One grain pair's contact as its owner (the lower index) evaluated it: the force on the
/// owner and on the partner [dyn] and f_s [dyn], all zero if the disks do not touch.
#[derive(Debug, Clone, Copy, Default)]
struct PairRecord {
    own: [f64; 2],
    partner: [f64; 2],
    f_s: f64,
}

impl CpuBackend {
    /// A backend holding `snapshot`, stepping with `threads` threads (0: all cores).
    pub fn new(model: Model, snapshot: &Snapshot, threads: usize) -> Result<CpuBackend> {
        let threads = if threads == 0 {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
        } else {
            threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("silo-cpu-{i}"))
            .build()
            .map_err(|e| DemError::Backend {
                backend: "cpu",
                message: format!("cannot start threads: {e}"),
            })?;
        let mut b = CpuBackend {
            model,
            pool: Arc::new(pool),
            threads,
            step: 0,
            base: snapshot.base,
            pos: Vec::new(),
            theta: Vec::new(),
            vel: Vec::new(),
            acc: Vec::new(),
            pred: Vec::new(),
            pred_next: Vec::new(),
            build_pos: Vec::new(),
            rebuild_pending: false,
            radius: Vec::new(),
            mass: Vec::new(),
            inertia: Vec::new(),
            inv_mass: Vec::new(),
            inv_inertia: Vec::new(),
            nl: NeighborList::new(0),
            wall_zeta: Vec::new(),
            slot_force: Vec::new(),
            wall_force: Vec::new(),
            recorded: false,
            pair: Vec::new(),
            partner_history_stale: false,
            reference_gather: false,
        };
        b.upload(snapshot)?;
        Ok(b)
    }

    /// The model constants in use.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Mean number of listed neighbours per grain (diagnostics).
    pub fn mean_list_len(&self) -> f64 {
        self.nl.len.iter().map(|&l| l as f64).sum::<f64>() / self.nl.len.len().max(1) as f64
    }

    /// Number of neighbour-list builds so far.
    pub fn neighbor_builds(&self) -> u64 {
        self.nl.builds
    }

    /// Evaluates every grain pair from both of its sides in one fused pass (`true`: the
    /// reference path, as the CUDA kernels do) instead of once per pair in a pass before the
    /// integration (`false`, the default and about 1.2× faster). Both give bitwise the same
    /// trajectory (tested); the switch exists for that test and for benchmarks.
    pub fn set_reference_gather(&mut self, on: bool) {
        self.sync_partner_history();
        self.reference_gather = on;
    }

    /// Brings every grain's copy of pair ζ up to date (see `NeighborList::sync_partner_history`).
    fn sync_partner_history(&mut self) {
        if self.partner_history_stale {
            self.nl.sync_partner_history();
            self.partner_history_stale = false;
        }
    }

    fn base_now(&self) -> f64 {
        self.base.height(self.step, self.model.dt)
    }

    /// One step of eq. 8: the pair pass (unless on the reference path), then one fused pass
    /// over the grains. On entry `pred` holds the predictor of this step, r(t+dt) and
    /// v_p(t+dt). For each grain the fused pass gathers its forces at (r(t+dt), v_p), applies
    /// the corrector, and immediately predicts the following step into the other buffers
    /// (others still read this step's values).
    fn step_once(&mut self, record: bool) -> Result<()> {
        let m = self.model;
        let next = self.step + 1;
        let base_z = self.base.height(next, m.dt);
        if self.rebuild_pending {
            self.rebuild(base_z, next)?;
            self.rebuild_pending = false;
        }
        let full = self.reference_gather;
        if !full {
            self.pair_pass(base_z);
        }
        let (max_d2, bad, fast) = match (record, full) {
            (true, true) => self.fused_pass::<true, true>(base_z, self.base.velocity),
            (false, true) => self.fused_pass::<false, true>(base_z, self.base.velocity),
            (true, false) => self.fused_pass::<true, false>(base_z, self.base.velocity),
            (false, false) => self.fused_pass::<false, false>(base_z, self.base.velocity),
        };
        std::mem::swap(&mut self.pred, &mut self.pred_next);
        self.step = next;
        self.recorded = record;
        if bad != usize::MAX {
            return Err(DemError::NonFinite {
                step: next,
                grain: bad,
                what: "a non-finite force or position".into(),
            });
        }
        if fast != usize::MAX {
            return Err(DemError::TooFast {
                step: next,
                grain: fast,
                skin: m.skin,
            });
        }
        // The list is rebuilt at the start of the next step, so that the recorded forces of
        // this one still match its slots.
        self.rebuild_pending = max_d2 > 0.25 * m.skin * m.skin;
        Ok(())
    }

    /// Evaluates every grain pair once, by its owner (the lower index), at the predicted
    /// state, advancing the owner's copy of ζ; the fused pass then gathers the records.
    fn pair_pass(&mut self, base_z: f64) {
        let inputs = ForceInputs {
            model: &self.model,
            pred: &self.pred,
            ids: &self.nl.ids,
            len: &self.nl.len,
            base_z,
            base_v: self.base.velocity,
            dt_hist: self.model.dt,
        };
        let (lower, pair_at) = (&self.nl.lower, &self.nl.pair_at);
        self.nl
            .zeta
            .par_chunks_mut(CHUNK * SLOTS)
            .zip(self.pair.par_chunks_mut(CHUNK * SLOTS))
            .enumerate()
            .for_each(|(c, (zeta, records))| {
                for k in 0..zeta.len() / SLOTS {
                    let i = c * CHUNK + k;
                    inputs.owned_pairs(
                        i,
                        lower[i] as usize,
                        &mut zeta[k * SLOTS..(k + 1) * SLOTS],
                        &pair_at[i * SLOTS..(i + 1) * SLOTS],
                        records,
                        c * CHUNK * SLOTS,
                    );
                }
            });
        self.partner_history_stale = true;
    }

    /// The fused force + corrector + predictor pass. Returns the largest squared displacement
    /// of the new predicted positions since the last list build, the first grain with a
    /// non-finite acceleration or position, and the first grain that moved more than half
    /// the skin in this one step (`usize::MAX` if none). With `FULL` each grain evaluates all
    /// of its pairs itself; otherwise it gathers the records of [`CpuBackend::pair_pass`].
    fn fused_pass<const RECORD: bool, const FULL: bool>(
        &mut self,
        base_z: f64,
        base_v: f64,
    ) -> (f64, usize, usize) {
        let dt = self.model.dt;
        let g = self.model.gravity;
        let half_skin2 = 0.25 * self.model.skin * self.model.skin;
        let inputs = ForceInputs {
            model: &self.model,
            pred: &self.pred,
            ids: &self.nl.ids,
            len: &self.nl.len,
            base_z,
            base_v,
            dt_hist: dt,
        };
        let (inv_mass, inv_inertia, ref_pos) =
            (&self.inv_mass, &self.inv_inertia, &self.nl.ref_pos);
        let (pairs, lower, pair_at) = (&self.pair, &self.nl.lower, &self.nl.pair_at);
        self.vel
            .par_chunks_mut(CHUNK)
            .zip(self.acc.par_chunks_mut(CHUNK))
            .zip(self.theta.par_chunks_mut(CHUNK))
            .zip(self.pos.par_chunks_mut(CHUNK))
            .zip(self.pred_next.par_chunks_mut(CHUNK))
            .zip(self.nl.zeta.par_chunks_mut(CHUNK * SLOTS))
            .zip(self.wall_zeta.par_chunks_mut(CHUNK))
            .zip(self.slot_force.par_chunks_mut(CHUNK * SLOTS))
            .zip(self.wall_force.par_chunks_mut(CHUNK))
            .enumerate()
            .map(
                |(
                    c,
                    (
                        (((((((vel, acc), theta), pos), pred_out), zeta), wall_zeta), slot_force),
                        wall_force,
                    ),
                )| {
                    let mut fast = usize::MAX;
                    let mut bad = usize::MAX;
                    let mut max_d2 = 0.0f64;
                    for k in 0..vel.len() {
                        let i = c * CHUNK + k;
                        let f = if FULL {
                            inputs.grain::<true, RECORD>(
                                i,
                                &mut zeta[k * SLOTS..(k + 1) * SLOTS],
                                &mut wall_zeta[k],
                                &mut slot_force[k * SLOTS..(k + 1) * SLOTS],
                                &mut wall_force[k],
                            )
                        } else {
                            inputs.gather::<RECORD>(
                                i,
                                pairs,
                                lower,
                                pair_at,
                                &mut wall_zeta[k],
                                &mut slot_force[k * SLOTS..(k + 1) * SLOTS],
                                &mut wall_force[k],
                            )
                        };
                        let a_new = [
                            f[0] * inv_mass[i],
                            f[1] * inv_mass[i] - g,
                            f[2] * inv_inertia[i],
                        ];
                        let (v, a) = (&mut vel[k], &mut acc[k]);
                        // Rotation angle: θ(t+dt) from ω(t), α(t) (eq. 8, first line).
                        theta[k] = predict(theta[k], v[2], a[2], dt).0;
                        for d in 0..3 {
                            v[d] = correct(v[d], a[d], a_new[d], dt); // eq. 8, last line
                        }
                        *a = a_new;
                        // Predictor of the next step (eq. 8, first two lines).
                        let r = inputs.pred[i];
                        pos[k] = [r[0], r[1]]; // r(t+dt) becomes the current centre
                        let (x, vx) = predict(r[0], v[0], a[0], dt);
                        let (z, vz) = predict(r[1], v[1], a[1], dt);
                        pred_out[k] = [x, z, vx, vz, v[2] + a[2] * dt, r[5]];
                        let (dx, dz) = (x - ref_pos[i][0], z - ref_pos[i][1]);
                        let d2 = dx * dx + dz * dz;
                        let (sx, sz) = (x - r[0], z - r[1]);
                        if d2.is_finite() && a_new[2].is_finite() && vz.is_finite() {
                            max_d2 = max_d2.max(d2);
                            if sx * sx + sz * sz > half_skin2 && fast == usize::MAX {
                                fast = i;
                            }
                        } else if bad == usize::MAX {
                            bad = i;
                        }
                    }
                    (max_d2, bad, fast)
                },
            )
            .reduce(
                || (0.0, usize::MAX, usize::MAX),
                |a, b| (a.0.max(b.0), a.1.min(b.1), a.2.min(b.2)),
            )
    }

    /// Records the contact forces of the current state (r(t), v(t)) without changing it.
    fn record_pass(&mut self) {
        self.sync_partner_history();
        // `pred_next` is scratch between steps: fill it with the current state.
        for i in 0..self.pos.len() {
            let (r, v) = (self.pos[i], self.vel[i]);
            self.pred_next[i] = [r[0], r[1], v[0], v[1], v[2], self.radius[i]];
        }
        let inputs = ForceInputs {
            model: &self.model,
            pred: &self.pred_next,
            ids: &self.nl.ids,
            len: &self.nl.len,
            base_z: self.base.height(self.step, self.model.dt),
            base_v: self.base.velocity,
            dt_hist: 0.0,
        };
        let (zeta, wall_zeta) = (&self.nl.zeta, &self.wall_zeta);
        self.slot_force
            .par_chunks_mut(CHUNK * SLOTS)
            .zip(self.wall_force.par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (slot_force, wall_force))| {
                for k in 0..wall_force.len() {
                    let i = c * CHUNK + k;
                    let mut z = [0.0; SLOTS];
                    z.copy_from_slice(&zeta[i * SLOTS..(i + 1) * SLOTS]);
                    let mut wz = wall_zeta[i];
                    inputs.grain::<false, true>(
                        i,
                        &mut z,
                        &mut wz,
                        &mut slot_force[k * SLOTS..(k + 1) * SLOTS],
                        &mut wall_force[k],
                    );
                }
            });
    }

    /// Predicts r(t+dt), v_p(t+dt) of every grain from the current state (eq. 8).
    fn predict_all(&mut self) {
        let dt = self.model.dt;
        for i in 0..self.pos.len() {
            let (r, v, a) = (self.pos[i], self.vel[i], self.acc[i]);
            self.pred[i] = predicted(r[0], r[1], v, a, self.radius[i], dt);
        }
    }

    /// Rebuilds the neighbour list at the predicted centres of the next step.
    fn rebuild(&mut self, base_z: f64, step: u64) -> Result<()> {
        self.sync_partner_history(); // the build carries ζ over from each grain's own slots
        let m = self.model;
        for (b, p) in self.build_pos.iter_mut().zip(&self.pred) {
            *b = [p[0], p[1]];
        }
        self.nl.build(
            &self.build_pos,
            &self.radius,
            m.width,
            base_z,
            m.radius_max,
            m.skin,
            step,
        )
    }

    fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for i in 0..self.vel.len() {
            let v = self.vel[i];
            e += 0.5 * self.mass[i] * (v[0] * v[0] + v[1] * v[1])
                + 0.5 * self.inertia[i] * v[2] * v[2];
        }
        e
    }
}

impl Backend for CpuBackend {
    fn name(&self) -> &'static str {
        "cpu"
    }

    fn device(&self) -> String {
        let model = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|s| {
                s.lines()
                    .find(|l| l.starts_with("model name"))
                    .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
            })
            .unwrap_or_else(|| "unknown CPU".into());
        format!(
            "{model}, {} thread{}",
            self.threads,
            if self.threads == 1 { "" } else { "s" }
        )
    }

    fn grains(&self) -> usize {
        self.pos.len()
    }

    fn step(&self) -> u64 {
        self.step
    }

    fn time(&self) -> f64 {
        self.step as f64 * self.model.dt
    }

    fn base(&self) -> BaseMotion {
        self.base
    }

    fn set_base_velocity(&mut self, velocity: f64) -> Result<()> {
        if !velocity.is_finite() {
            return Err(DemError::InvalidParameter {
                name: "base velocity",
                value: velocity,
                reason: "must be finite".into(),
            });
        }
        self.base = BaseMotion {
            z0: self.base_now(),
            velocity,
            step0: self.step,
        };
        Ok(())
    }

    fn advance(&mut self, steps: u64) -> Result<()> {
        let pool = Arc::clone(&self.pool);
        pool.install(|| {
            for k in 0..steps {
                self.step_once(k + 1 == steps)?;
            }
            Ok(())
        })
    }

    fn observe(&mut self, req: &ObserveRequest) -> Result<Observation> {
        if !self.recorded {
            let pool = Arc::clone(&self.pool);
            pool.install(|| self.record_pass());
            self.recorded = true;
        }
        let frame = ContactFrame {
            width: self.model.width,
            base_z: self.base_now(),
            pos: &self.pos,
            radius: &self.radius,
            ids: &self.nl.ids,
            len: &self.nl.len,
            slot_force: &self.slot_force,
            wall_force: &self.wall_force,
        };
        Ok(Observation::compute(
            &frame,
            req,
            self.step,
            self.time(),
            self.kinetic_energy(),
        ))
    }

    fn download(&self) -> Result<Snapshot> {
        let n = self.pos.len();
        let mut g = GrainState::default();
        for i in 0..n {
            g.x.push(self.pos[i][0]);
            g.z.push(self.pos[i][1]);
            g.theta.push(self.theta[i]);
            g.vx.push(self.vel[i][0]);
            g.vz.push(self.vel[i][1]);
            g.omega.push(self.vel[i][2]);
            g.ax.push(self.acc[i][0]);
            g.az.push(self.acc[i][1]);
            g.alpha.push(self.acc[i][2]);
        }
        g.radius = self.radius.clone();
        g.mass = self.mass.clone();
        g.inertia = self.inertia.clone();
        let mut h = ContactHistory::default();
        for i in 0..n {
            for s in 0..self.nl.len[i] as usize {
                let j = self.nl.ids[i * SLOTS + s];
                let z = self.nl.zeta[i * SLOTS + s];
                if (i as u32) < j && z != 0.0 {
                    h.pairs.push((i as u32, j, z));
                }
            }
            for (k, &z) in self.wall_zeta[i].iter().enumerate() {
                if z != 0.0 {
                    h.walls.push((i as u32, k as u8, z));
                }
            }
        }
        Ok(Snapshot {
            step: self.step,
            time: self.time(),
            base: self.base,
            grains: g,
            history: h,
        })
    }

    fn upload(&mut self, snap: &Snapshot) -> Result<()> {
        snap.check_upload(self.model.radius_max)?;
        let g = &snap.grains;
        let n = g.len();
        self.step = snap.step;
        self.base = snap.base;
        self.pos = (0..n).map(|i| [g.x[i], g.z[i]]).collect();
        self.theta = g.theta.clone();
        self.vel = (0..n).map(|i| [g.vx[i], g.vz[i], g.omega[i]]).collect();
        self.acc = (0..n).map(|i| [g.ax[i], g.az[i], g.alpha[i]]).collect();
        self.pred = vec![[0.0; 6]; n];
        self.pred_next = vec![[0.0; 6]; n];
        self.build_pos = vec![[0.0; 2]; n];
        self.rebuild_pending = false;
        self.radius = g.radius.clone();
        self.mass = g.mass.clone();
        self.inertia = g.inertia.clone();
        self.inv_mass = g.mass.iter().map(|m| 1.0 / m).collect();
        self.inv_inertia = g.inertia.iter().map(|i| 1.0 / i).collect();
        self.wall_zeta = vec![[0.0; 3]; n];
        self.slot_force = vec![[0.0; 2]; n * SLOTS];
        self.wall_force = vec![[ContactForce::default(); 3]; n];
        self.nl = NeighborList::new(n);
        self.pair = vec![PairRecord::default(); n * SLOTS];
        self.partner_history_stale = false;
        self.predict_all();
        let pool = Arc::clone(&self.pool);
        let base_z = self.base_now();
        pool.install(|| self.rebuild(base_z, snap.step))?;
        // Each pair's ζ goes into both grains' slots; wall ζ by (grain, wall).
        let mut wall_zeta = std::mem::take(&mut self.wall_zeta);
        let placed = snap.history.place(
            n,
            |i, j, z| self.set_pair_history(i, j, z),
            |i, w, z| wall_zeta[i][w] = z,
        );
        self.wall_zeta = wall_zeta;
        placed?;
        self.recorded = false;
        Ok(())
    }
}

impl CpuBackend {
    fn set_pair_history(&mut self, i: usize, j: usize, z: f64) -> bool {
        let l = self.nl.len[i] as usize;
        match self.nl.ids[i * SLOTS..i * SLOTS + l]
            .iter()
            .position(|&o| o as usize == j)
        {
            Some(s) => {
                self.nl.zeta[i * SLOTS + s] = z;
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init;
    use silo_plan::Plan;

    /// Bit patterns of a value's `Debug` form: `{:?}` prints every f64 so that it reads back
    /// exactly, and tells −0.0 from +0.0.
    fn bits<T: std::fmt::Debug>(v: &T) -> String {
        format!("{v:?}")
    }

    /// Pairs evaluated once by their owner (the default) give bitwise the trajectory, the
    /// contact forces and the measurements of the reference path that evaluates every pair
    /// from both sides: a column poured, settling on a moving base, with many list rebuilds,
    /// a restart from a snapshot (whose first observation re-evaluates the forces) and
    /// switching paths mid-run.
    /// A column under gravity × 40 (it lands and is in contact within a few 10 000 steps) and
    /// two backends on it: the pair pass and the both-sides reference.
    fn landing_pair(plan: &mut Plan) -> (Model, Snapshot, CpuBackend, CpuBackend) {
        plan.gravity *= 40.0;
        let model = Model::from_plan(plan).unwrap();
        let start = init::initial_snapshot(plan).unwrap();
        let once = CpuBackend::new(model, &start, 2).unwrap();
        let mut both = CpuBackend::new(model, &start, 2).unwrap();
        both.set_reference_gather(true);
        (model, start, once, both)
    }

    #[test]
    fn pairs_once_equal_both_sides_bitwise() {
        let (model, _, mut once, mut both) = landing_pair(&mut Plan::paper(500, 3));
        let every = ObserveRequest::everything();
        for round in 0..30 {
            if round == 20 {
                once.set_base_velocity(-5.0).unwrap();
                both.set_base_velocity(-5.0).unwrap();
            }
            once.advance(1500).unwrap();
            both.advance(1500).unwrap();
            let (a, b) = (once.download().unwrap(), both.download().unwrap());
            assert_eq!(bits(&a), bits(&b), "state after round {round}");
            if round % 5 == 4 {
                let (a, b) = (once.observe(&every).unwrap(), both.observe(&every).unwrap());
                assert_eq!(bits(&a), bits(&b), "observation after round {round}");
            }
        }
        assert!(
            once.neighbor_builds() >= 8,
            "{} builds",
            once.neighbor_builds()
        );
        // Restarted from a snapshot: the first observation evaluates the forces afresh.
        let snap = once.download().unwrap();
        let mut again = CpuBackend::new(model, &snap, 1).unwrap();
        let mut again_both = CpuBackend::new(model, &snap, 1).unwrap();
        again_both.set_reference_gather(true);
        let (a, b) = (
            again.observe(&every).unwrap(),
            again_both.observe(&every).unwrap(),
        );
        assert_eq!(bits(&a), bits(&b), "observation after a restart");
        let n = a.contacts.as_ref().map_or(0, |c| c.len());
        assert!(n > 100, "a column in contact: {n} contacts");
        // Switching path mid-run keeps the ζ copies consistent.
        again.advance(700).unwrap();
        again.set_reference_gather(true);
        again.advance(700).unwrap();
        both.advance(1400).unwrap();
        assert_eq!(
            bits(&again.download().unwrap()),
            bits(&both.download().unwrap())
        );
    }

    /// The other Coulomb-cap rules keep the pair pass exact too: clamping and freezing are
    /// the same from either side of a pair (`contact.cap`; docs/model.md).
    #[test]
    fn pairs_once_equal_both_sides_under_every_cap_rule() {
        for cap in [silo_plan::CapRule::Clamp, silo_plan::CapRule::Freeze] {
            let mut plan = Plan::paper(300, 5);
            plan.contact.cap = cap;
            let (model, start, mut once, mut both) = landing_pair(&mut plan);
            assert_eq!(model.law.cap, cap);
            for round in 0..24 {
                if round == 16 {
                    once.set_base_velocity(-5.0).unwrap();
                    both.set_base_velocity(-5.0).unwrap();
                }
                once.advance(1500).unwrap();
                both.advance(1500).unwrap();
                let (a, b) = (once.download().unwrap(), both.download().unwrap());
                assert_eq!(bits(&a), bits(&b), "{cap:?}: state after round {round}");
            }
            // Not vacuous: contacts reached their cap, so the rule changed the trajectory.
            plan.contact.cap = silo_plan::CapRule::Stop;
            let mut stop = CpuBackend::new(Model::from_plan(&plan).unwrap(), &start, 2).unwrap();
            for round in 0..24 {
                if round == 16 {
                    stop.set_base_velocity(-5.0).unwrap();
                }
                stop.advance(1500).unwrap();
            }
            assert_ne!(
                bits(&stop.download().unwrap()),
                bits(&once.download().unwrap()),
                "{cap:?} gave the same trajectory as Stop"
            );
        }
    }
}
