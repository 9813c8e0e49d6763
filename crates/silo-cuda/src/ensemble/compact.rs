//! The group of a sweep's points on one GPU, rebuilt without the silos of the points that left:
//! [`CudaGroup`].

use super::backend::ensemble_max_batch;
use super::upload::{load_kernels, load_kernels_cubin};
use super::*;
use std::sync::Mutex;
use std::time::Instant;

/// A CUDA ensemble as the group of a sweep's points (`silo_dem::Lockstep`), compacted as they
/// leave.
///
/// The points of a sweep end at different steps (a settle stage ends when its column is still),
/// but an ensemble launches a thread for every grain it was built with, finished silos included,
/// and keeps the launch path chosen for its first size: the last points of the 45-point campaign
/// stepped at the whole ensemble's 15–17 µs a step. So once the silos of the points that left
/// hold enough of its grains ([`Compaction`], SILO_CUDA_COMPACT), the group downloads the others
/// and builds an ensemble of just them on the same context, with the launch path and kernels of
/// their size (the kernels of every smaller size's variant are compiled and loaded beforehand, on
/// a thread of their own), and goes on with it. A restored state continues bitwise (the lists'
/// rebuild at the upload changes nothing: docs/model.md, "Neighbour search"), so each silo's
/// trajectory stays the one it has alone. A silo is dropped only once its point has released it
/// (it never asks for it again); a failed point's silo, switched off but still read for its
/// failure record, holds the compaction back until then. If a rebuild fails (no memory for both
/// layouts at once, say), the group goes on with the ensemble it has and compacts no more.
pub struct CudaGroup {
    e: CudaEnsemble,
    tuning: Tuning,
    policy: Compaction,
    /// Each silo's index in `e`; None once it was released and compacted away.
    at: Vec<Option<usize>>,
    /// The silo of each of `e`'s silos.
    outer: Vec<usize>,
    /// Each silo's grains.
    grains: Vec<usize>,
    /// Each silo's base motion when it was compacted away (the current one is `e`'s).
    bases: Vec<BaseMotion>,
    /// Whether each silo's point has left.
    released: Vec<bool>,
    /// Kernels of the variants of the smaller sizes, loaded by a thread of their own.
    spare: Arc<Mutex<Vec<Kernels>>>,
    compactions: u64,
    compacting_s: f64,
    /// Why compaction stopped, if a rebuild failed.
    stopped: Option<String>,
}

impl CudaGroup {
    /// The silos of `snapshots` (one per model) as one ensemble on GPU `ordinal`, compacted as
    /// SILO_CUDA_COMPACT says (auto where unset: settings.rs's `COMPACT_DEFAULT`).
    pub fn on_device(
        models: &[Model],
        snapshots: &[Snapshot],
        ordinal: usize,
    ) -> Result<CudaGroup> {
        let tuning = Tuning::read().map_err(gpu_err)?;
        Self::tuned(models, snapshots, ordinal, tuning.compact, tuning)
    }

    /// The same, compacted as `policy` says (tests: [`Compaction::Always`] takes the rebuild at
    /// every point's end).
    pub fn with_compaction(
        models: &[Model],
        snapshots: &[Snapshot],
        ordinal: usize,
        policy: Compaction,
    ) -> Result<CudaGroup> {
        let tuning = Tuning::read().map_err(gpu_err)?;
        Self::tuned(models, snapshots, ordinal, policy, tuning)
    }

    fn tuned(
        models: &[Model],
        snapshots: &[Snapshot],
        ordinal: usize,
        policy: Compaction,
        tuning: Tuning,
    ) -> Result<CudaGroup> {
        CudaEnsemble::checked(models, snapshots, ordinal)?;
        let e = CudaEnsemble::open(models, snapshots, ordinal, &tuning)?;
        let g = CudaGroup {
            tuning,
            policy,
            at: (0..e.silos()).map(Some).collect(),
            outer: (0..e.silos()).collect(),
            grains: snapshots.iter().map(|s| s.grains.len()).collect(),
            bases: snapshots.iter().map(|s| s.base).collect(),
            released: vec![false; e.silos()],
            spare: Arc::new(Mutex::new(Vec::new())),
            compactions: 0,
            compacting_s: 0.0,
            stopped: None,
            e,
        };
        if policy != Compaction::Never {
            g.preload();
        }
        Ok(g)
    }

    /// The ensemble stepping the silos still held.
    pub fn ensemble(&self) -> &CudaEnsemble {
        &self.e
    }

    /// Why the group compacts no more, if a rebuild failed.
    pub fn compaction_stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    /// Compiles and loads, on a thread of its own, the kernels of every variant a smaller
    /// ensemble of these silos takes (at most a few: the variant changes only at the size bounds
    /// of settings.rs), so that a compaction does not wait seconds for NVRTC and the driver.
    /// They are compiled to machine code (a CUBIN) by NVRTC there: a PTX module loaded beside a
    /// running ensemble held its context while the driver compiled it, and on a card whose
    /// compute cache was cold the ensemble's observations waited for it (an H100, 2026-12-24: the
    /// campaign's observing 11.0 s against 2.3). A failure here only means the compaction loads
    /// them itself.
    fn preload(&self) {
        let smallest = self.grains.iter().copied().min().unwrap_or(1).max(1);
        let mut variants: Vec<Variant> = Vec::new();
        for g in smallest..self.e.n {
            let v = self.tuning.variant(g);
            if v != self.e.k.variant && !variants.contains(&v) {
                variants.push(v);
            }
        }
        if variants.is_empty() {
            return;
        }
        let (ctx, spare) = (self.e.ctx.clone(), self.spare.clone());
        let _ = std::thread::Builder::new()
            .name("silo-cuda-preload".into())
            .spawn(move || {
                for v in variants {
                    if let Ok(k) = load_kernels_cubin(&ctx, v)
                        && let Ok(mut s) = spare.lock()
                    {
                        s.push(k);
                    }
                }
            });
    }

    /// `silo`'s index in the ensemble, or an error once it was compacted away.
    fn inner(&self, silo: usize) -> Result<usize> {
        match self.at.get(silo) {
            Some(Some(i)) => Ok(*i),
            Some(None) => Err(DemError::StateMismatch(format!(
                "silo {silo} of the ensemble has left it; it holds that silo's state no more"
            ))),
            None => Err(DemError::StateMismatch(format!(
                "the ensemble has {} silos, not silo {silo}",
                self.at.len()
            ))),
        }
    }

    /// Rebuilds the ensemble without the released silos where the policy says so and no silo
    /// is switched off unreleased.
    fn compact_if_due(&mut self) {
        if self.stopped.is_some() || self.policy == Compaction::Never {
            return;
        }
        let mut left = 0;
        for (s, at) in self.at.iter().enumerate() {
            let Some(i) = *at else { continue };
            if self.released[s] {
                left += self.grains[s];
            } else if self.e.params[i].active == 0 {
                // A failed point still reading its silo for its failure record.
                return;
            }
        }
        if !self.policy.due(left, self.e.n) {
            return;
        }
        let keep: Vec<usize> = (0..self.at.len())
            .filter(|&s| self.at[s].is_some() && !self.released[s])
            .collect();
        if keep.is_empty() {
            return;
        }
        let t = Instant::now();
        match self.rebuilt(&keep) {
            Ok(e) => {
                for (s, at) in self.at.iter_mut().enumerate() {
                    if let Some(i) = *at
                        && self.released[s]
                    {
                        self.bases[s] = self.e.bases[i];
                        *at = None;
                    }
                }
                for (i, &s) in keep.iter().enumerate() {
                    self.at[s] = Some(i);
                }
                self.outer = keep;
                self.e = e;
                self.compactions += 1;
            }
            Err(err) => self.stopped = Some(err.to_string()),
        }
        self.compacting_s += t.elapsed().as_secs_f64();
    }

    /// An ensemble of the silos `keep` (in their order) at their current state, on the same
    /// context and stream settings, with the kernels of its size.
    fn rebuilt(&self, keep: &[usize]) -> Result<CudaEnsemble> {
        let mut models = Vec::with_capacity(keep.len());
        let mut snaps = Vec::with_capacity(keep.len());
        for &s in keep {
            let i = self.inner(s)?;
            models.push(self.e.models[i]);
            snaps.push(self.e.download(i)?);
        }
        let grains: usize = snaps.iter().map(|s| s.grains.len()).sum();
        let variant = self.tuning.variant(grains);
        let spare = self
            .spare
            .lock()
            .ok()
            .and_then(|s| s.iter().find(|k| k.variant == variant).cloned());
        let k = match spare {
            Some(k) => k,
            None if self.e.k.variant == variant => self.e.k.clone(),
            None => load_kernels(&self.e.ctx, variant)?,
        };
        CudaEnsemble::assemble(
            &models,
            &snaps,
            self.e.ordinal,
            self.e.ctx.clone(),
            k,
            &self.tuning,
        )
    }
}

impl silo_dem::Group for CudaGroup {
    fn name(&self) -> &'static str {
        "cuda"
    }
    fn device(&self) -> String {
        self.e.device_and_stepping()
    }
    fn silos(&self) -> usize {
        self.at.len()
    }
    fn grains(&self, silo: usize) -> usize {
        self.grains[silo]
    }
    fn dt(&self) -> f64 {
        self.e.dt
    }
    fn step(&self) -> u64 {
        self.e.step
    }
    fn advance(&mut self, steps: u64) -> Result<Vec<(usize, DemError)>> {
        // Only here, before any step: the forces the next observation reads are then those
        // this advance's last step recorded, as without the rebuild.
        self.compact_if_due();
        let failed = self.e.advance_group(steps)?;
        Ok(failed
            .into_iter()
            .map(|(i, e)| (self.outer[i], e))
            .collect())
    }
    fn deactivate(&mut self, silo: usize) -> Result<()> {
        match self.at.get(silo) {
            Some(Some(i)) => self.e.deactivate(*i),
            _ => Ok(()),
        }
    }
    fn release(&mut self, silo: usize) -> Result<()> {
        if let Some(r) = self.released.get_mut(silo) {
            *r = true;
        }
        self.deactivate(silo)
    }
    fn compactions(&self) -> (u64, f64) {
        (self.compactions, self.compacting_s)
    }
    fn observe(&mut self, silo: usize, req: &ObserveRequest) -> Result<Observation> {
        let i = self.inner(silo)?;
        self.e.observe(i, req)
    }
    fn observe_many(&mut self, reqs: &[(usize, ObserveRequest)]) -> Vec<Result<Observation>> {
        let inner: Vec<Result<usize>> = reqs.iter().map(|(s, _)| self.inner(*s)).collect();
        let held: Vec<(usize, ObserveRequest)> = reqs
            .iter()
            .zip(&inner)
            .filter_map(|((_, r), i)| i.as_ref().ok().map(|&i| (i, r.clone())))
            .collect();
        let mut results = self.e.observe_many(&held).into_iter();
        inner
            .into_iter()
            .map(|i| match i {
                Ok(_) => results.next().unwrap_or_else(|| {
                    Err(DemError::Backend {
                        backend: "cuda",
                        message: "an observation of the ensemble returned no result".into(),
                    })
                }),
                Err(e) => Err(e),
            })
            .collect()
    }
    fn download(&self, silo: usize) -> Result<Snapshot> {
        self.e.download(self.inner(silo)?)
    }
    fn base(&self, silo: usize) -> BaseMotion {
        match self.at.get(silo) {
            Some(Some(i)) => self.e.base(*i),
            _ => self.bases[silo],
        }
    }
    fn set_base_velocity(&mut self, silo: usize, velocity: f64) -> Result<()> {
        let i = self.inner(silo)?;
        self.e.set_base_velocity(i, velocity)
    }
    /// That of the ensemble the group was built as (the members read it once).
    fn max_batch(&self) -> u64 {
        ensemble_max_batch(self.grains.iter().sum())
    }
}
