//! The `Group` and `Backend` impls: an ensemble shared by the points of a sweep, and
//! [`CudaBackend`], an ensemble of one.

use super::*;

impl silo_dem::Group for CudaEnsemble {
    fn name(&self) -> &'static str {
        "cuda"
    }
    fn device(&self) -> String {
        self.device_and_stepping()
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
    fn observe_many(&mut self, reqs: &[(usize, ObserveRequest)]) -> Vec<Result<Observation>> {
        CudaEnsemble::observe_many(self, reqs)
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
    /// About [`BATCH_SECONDS`] of the card's time ([`ensemble_max_batch`]): every batch end
    /// wakes the points' threads, which costs milliseconds for a large ensemble, while an
    /// interruption or a checkpoint waits at most for one batch.
    fn max_batch(&self) -> u64 {
        ensemble_max_batch(self.n)
    }
}

/// Seconds of stepping a point of a CUDA ensemble asks for at most in one advance (estimated at
/// [`BATCH_RATE`]).
pub const BATCH_SECONDS: f64 = 2.0;
/// The step rate the batch length is estimated with [particle-steps/s]: below what an H100 or
/// H200 reaches on a full card (5–8e9), so a batch takes at most about [`BATCH_SECONDS`].
pub const BATCH_RATE: f64 = 5e9;
/// Bounds of the longest batch of a CUDA ensemble [steps]: at least 20 000 (a million grains:
/// ≈ 2.5 s), at most 200 000 (a small silo: ≈ 1 s).
pub const ENSEMBLE_BATCH_RANGE: (u64, u64) = (20_000, 200_000);

/// The longest advance a point of a CUDA ensemble of `grains` asks for [steps]: about
/// [`BATCH_SECONDS`] of stepping at [`BATCH_RATE`], within [`ENSEMBLE_BATCH_RANGE`], rounded
/// down to 10 000 steps (the 45-point campaign's 94 500 grains: 100 000 steps, ≈ 1.7 s on an
/// H200). The batch ends of every point fall on its multiples (silo_dem::run), so they wake all
/// the points at once; where they fall changes no result.
pub fn ensemble_max_batch(grains: usize) -> u64 {
    let (lo, hi) = ENSEMBLE_BATCH_RANGE;
    let steps = BATCH_SECONDS * BATCH_RATE / grains.max(1) as f64;
    ((steps as u64).clamp(lo, hi) / 10_000 * 10_000).max(lo)
}

/// The CUDA backend for one silo: an ensemble of one.
pub struct CudaBackend {
    e: CudaEnsemble,
    model: Model,
}

impl CudaBackend {
    /// A backend holding `snapshot` on GPU 0. Fails cleanly without a driver or device.
    pub fn new(model: Model, snapshot: &Snapshot) -> Result<CudaBackend> {
        Self::on_device(model, snapshot, 0)
    }

    /// The same on GPU `ordinal`.
    pub fn on_device(model: Model, snapshot: &Snapshot, ordinal: usize) -> Result<CudaBackend> {
        Ok(CudaBackend {
            e: CudaEnsemble::on_device(&[model], std::slice::from_ref(snapshot), ordinal)?,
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
        self.e.device_and_stepping()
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
        self.e = CudaEnsemble::on_device(
            &[self.model],
            std::slice::from_ref(snapshot),
            self.e.ordinal,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_last_about_two_seconds_of_stepping_within_bounds() {
        assert_eq!(ensemble_max_batch(94_500), 100_000);
        assert_eq!(ensemble_max_batch(1_024_000), 20_000);
        assert_eq!(ensemble_max_batch(4_000), 200_000);
        assert_eq!(ensemble_max_batch(0), 200_000);
        for g in [1, 1000, 30_000, 64_000, 500_000, 10_000_000] {
            let b = ensemble_max_batch(g);
            assert!(
                (20_000..=200_000).contains(&b) && b.is_multiple_of(10_000),
                "{g}: {b}"
            );
            assert!(
                b <= ensemble_max_batch(g / 2),
                "{g}: longer batches for more grains"
            );
        }
    }
}
