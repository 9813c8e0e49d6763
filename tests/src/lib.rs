//! Shared helpers for silo's test suite: backend selection (one test body on every backend)
//! and small experiment builders.

use silo_dem::{
    Backend, BaseMotion, ContactHistory, CpuBackend, GrainState, Model, Result, Snapshot,
};
use silo_plan::Plan;

/// Whether a GPU is required (`SILO_REQUIRE_CUDA=1`, set by every GPU script): then a test
/// that would skip its CUDA part for want of a device fails instead.
pub fn cuda_required() -> bool {
    std::env::var("SILO_REQUIRE_CUDA").as_deref() == Ok("1")
}

/// Backends a physics test body runs on: the CPU always, CUDA where a driver and device are
/// present (elsewhere it is skipped, not failed — unless [`cuda_required`]; the reason is
/// printed). `SILO_TEST_BACKENDS=cuda` (comma-separated) restricts the list, e.g. on a GPU
/// machine; a restriction that leaves no backend fails the test.
pub fn backend_kinds() -> Vec<&'static str> {
    let mut kinds = vec!["cpu"];
    match cuda_device() {
        Ok(_) => kinds.push("cuda"),
        Err(why) => eprintln!("-- backend cuda skipped: {why}"),
    }
    if let Ok(only) = std::env::var("SILO_TEST_BACKENDS") {
        kinds.retain(|k| only.split(',').any(|o| o.trim() == *k));
        assert!(
            !kinds.is_empty(),
            "SILO_TEST_BACKENDS={only} leaves no available backend: nothing would be tested"
        );
    }
    kinds
}

/// The GPU's name, or why there is none (probed once per process). Panics when there is none
/// and [`cuda_required`].
pub fn cuda_device() -> std::result::Result<String, String> {
    static PROBE: std::sync::OnceLock<std::result::Result<String, String>> =
        std::sync::OnceLock::new();
    let probe = PROBE.get_or_init(silo_cuda::device_available).clone();
    if let Err(why) = &probe {
        assert!(
            !cuda_required(),
            "SILO_REQUIRE_CUDA=1 but there is no usable CUDA device: {why}"
        );
    }
    probe
}

/// Creates a backend of `kind` holding `snapshot`.
pub fn make_backend(
    kind: &str,
    model: Model,
    snapshot: &Snapshot,
    threads: usize,
) -> Result<Box<dyn Backend>> {
    match kind {
        "cpu" => Ok(Box::new(CpuBackend::new(model, snapshot, threads)?)),
        "cuda" => Ok(Box::new(silo_cuda::CudaBackend::new(model, snapshot)?)),
        other => panic!("unknown backend kind {other}"),
    }
}

/// Runs `f` once per available backend kind, labelling failures with the kind.
pub fn for_each_backend(mut f: impl FnMut(&'static str)) {
    for kind in backend_kinds() {
        eprintln!("-- backend {kind}");
        f(kind);
    }
}

/// The paper's material in a silo of width `width` with friction `mu` (grains and walls),
/// `count` grains, a compact lattice (spacing 1.02 max diameters) and v0 = 1 cm/s.
pub fn column_plan(count: usize, width: f64, mu: f64, seed: u64) -> Plan {
    let mut p = Plan::paper(count, seed);
    p.silo.width = width;
    p.silo.wall_friction = mu;
    p.grains.friction = mu;
    if let silo_plan::StageKind::Fill(f) = &mut p.stages[0].kind {
        f.spacing_factor = 1.02;
    }
    p
}

/// Total weight of a state's grains under gravity `g` [dyn].
pub fn weight(snapshot: &Snapshot, g: f64) -> f64 {
    snapshot.grains.total_mass() * g
}

/// Advances in batches of `batch` steps until the kinetic energy falls below `ke_below` or
/// `max_steps` have passed; returns the last kinetic energy.
pub fn settle(b: &mut dyn Backend, ke_below: f64, max_steps: u64, batch: u64) -> Result<f64> {
    let mut done = 0;
    loop {
        b.advance(batch)?;
        done += batch;
        let ke = b.observe(&Default::default())?.kinetic_energy;
        if ke < ke_below || done >= max_steps {
            return Ok(ke);
        }
    }
}

/// Disks of the plan's mean radius at (x, z) with velocity (v_x, v_z), no spin, a(0) = −g ẑ,
/// on a base at rest at z = 0.
pub fn disks(plan: &Plan, xs: &[(f64, f64, f64, f64)]) -> Snapshot {
    let r = plan.grains.radius_mean;
    let m = plan.grains.mass_ave();
    let mut g = GrainState::default();
    for &(x, z, vx, vz) in xs {
        g.x.push(x);
        g.z.push(z);
        g.theta.push(0.0);
        g.vx.push(vx);
        g.vz.push(vz);
        g.omega.push(0.0);
        g.ax.push(0.0);
        g.az.push(-plan.gravity);
        g.alpha.push(0.0);
        g.radius.push(r);
        g.mass.push(m);
        g.inertia.push(0.5 * m * r * r);
    }
    Snapshot {
        step: 0,
        time: 0.0,
        base: BaseMotion::at_rest(0.0, 0),
        grains: g,
        history: ContactHistory::default(),
    }
}
