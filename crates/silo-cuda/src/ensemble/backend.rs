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
    /// Ten times the CPU's: every batch wakes each point's thread, which costs milliseconds
    /// for a large ensemble, while 20 000 steps take 0.1–0.5 s on a card (3 s for a million
    /// grains), still prompt for an interruption.
    fn max_batch(&self) -> u64 {
        ENSEMBLE_MAX_BATCH
    }
}

/// The longest batch a point of a CUDA ensemble asks for [steps].
pub const ENSEMBLE_MAX_BATCH: u64 = 20_000;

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
