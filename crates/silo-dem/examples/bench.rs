//! Benchmark: particle-steps per second of a settled column on the CPU backend.
//!
//!     cargo run --release -p silo-dem --example bench -- --grains 4000 --threads 2
//!
//! The column is filled with the paper's protocol (R = 0.5 ± 0.1 cm, μ = μ_w = 0.6,
//! dt = t_coll/150) and settled first; the settled state is cached under
//! `target/silo-bench-cache/` so later runs time the same state without settling again.
//! Prints human-readable lines to stderr and, last, one JSON line to stdout.

use clap::Parser;
use silo_dem::{Backend, CpuBackend, Model, Snapshot, init};
use silo_plan::Plan;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Parser)]
struct Args {
    /// Number of grains.
    #[arg(long, default_value_t = 4000)]
    grains: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Timed steps.
    #[arg(long, default_value_t = 5000)]
    steps: u64,
    /// Silo width [cm]; default 20 up to 4 000 grains, else 20·√(N/4000).
    #[arg(long)]
    width: Option<f64>,
    /// Simulated settling time before timing [s].
    #[arg(long, default_value_t = 0.6)]
    settle: f64,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Do not read or write the settled-state cache.
    #[arg(long)]
    no_cache: bool,
    /// Time the reference path: every pair evaluated from both sides in one fused pass.
    #[arg(long)]
    reference: bool,
    /// Instead of timing, write the settled state and the same contact law as a LAMMPS input
    /// (`DIR/in.silo`, `DIR/data.silo`) for the side-by-side comparison of docs/performance.md.
    #[arg(long, value_name = "DIR")]
    lammps: Option<PathBuf>,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a = Args::parse();
    let width = a.width.unwrap_or(if a.grains <= 4000 {
        20.0
    } else {
        20.0 * (a.grains as f64 / 4000.0).sqrt()
    });
    let mut plan = Plan::paper(a.grains, a.seed);
    plan.silo.width = width;
    let model = Model::from_plan(&plan)?;
    let cache =
        PathBuf::from(std::env::var("CARGO_TARGET_DIR").unwrap_or_else(|_| "target".into()))
            .join("silo-bench-cache")
            .join(format!(
                "settled-n{}-w{}-s{}-t{}.json",
                a.grains, width, a.seed, a.settle
            ));
    let settled: Snapshot = match std::fs::read(&cache).ok().filter(|_| !a.no_cache) {
        Some(bytes) => serde_json::from_slice(&bytes)?,
        None => {
            let mut b = CpuBackend::new(model, &init::initial_snapshot(&plan)?, 0)?;
            let steps = (a.settle / model.dt).round() as u64;
            eprintln!(
                "settling {} grains in a {width} cm silo for {} s ({steps} steps)...",
                a.grains, a.settle
            );
            let t = Instant::now();
            let chunk = 50_000;
            let mut done = 0;
            while done < steps {
                let n = chunk.min(steps - done);
                b.advance(n)?;
                done += n;
                let o = b.observe(&Default::default())?;
                eprintln!(
                    "  t = {:.3} s  KE = {:.3e} erg  base force = {:.4e} dyn  ({:.1} s)",
                    b.time(),
                    o.kinetic_energy,
                    o.walls.base_normal,
                    t.elapsed().as_secs_f64()
                );
            }
            let snap = b.download()?;
            if !a.no_cache {
                std::fs::create_dir_all(cache.parent().unwrap())?;
                std::fs::write(&cache, serde_json::to_vec(&snap)?)?;
            }
            snap
        }
    };
    if let Some(dir) = &a.lammps {
        write_lammps(dir, &model, &settled, a.steps)?;
        eprintln!(
            "wrote {0}/in.silo and {0}/data.silo ({1} grains, {2} timed steps)",
            dir.display(),
            a.grains,
            a.steps
        );
        return Ok(());
    }
    let mut b = CpuBackend::new(model, &settled, a.threads)?;
    b.set_reference_gather(a.reference);
    b.advance(200)?; // warm-up
    let t = Instant::now();
    b.advance(a.steps)?;
    let seconds = t.elapsed().as_secs_f64();
    let o = b.observe(&Default::default())?;
    let contacts = b.download()?.history.pairs.len();
    eprintln!(
        "mean list length {:.2}, sliding-history pairs {contacts}",
        b.mean_list_len()
    );
    let rate = a.grains as f64 * a.steps as f64 / seconds;
    eprintln!(
        "{} grains, L = {width} cm, {} on {}: {} steps in {seconds:.3} s = {rate:.3e} particle-steps/s (KE {:.2e} erg, {} list builds)",
        a.grains,
        b.name(),
        b.device(),
        a.steps,
        o.kinetic_energy,
        b.neighbor_builds()
    );
    println!(
        "{}",
        serde_json::json!({
            "backend": b.name(),
            "device": b.device(),
            "grains": a.grains,
            "width_cm": width,
            "threads": a.threads,
            "steps": a.steps,
            "seconds": seconds,
            "particle_steps_per_second": rate,
            "kinetic_energy_erg": o.kinetic_energy,
            "neighbor_builds": b.neighbor_builds(),
            "reference_gather": a.reference,
        })
    );
    Ok(())
}

/// Writes the settled state and the model as a LAMMPS run of the same law (units cgs, 2d;
/// LAMMPS's y is our z): `pair_style granular` with `hooke` k_n γ_n, `damping velocity`,
/// `tangential linear_history` k_s, γ_s/γ_n, μ, `limit_damping` (no attraction, as
/// f_n = max(0, …)), the same law at the three walls through `fix wall/gran granular`, disks of
/// areal density ρ (`set density/disc`) integrated by `fix nve/sphere disc`, the same skin and
/// time step. It runs 200 warm-up steps, then `steps` timed ones ("Loop time" of the second run).
fn write_lammps(
    dir: &std::path::Path,
    model: &Model,
    snap: &Snapshot,
    steps: u64,
) -> Result<(), Box<dyn std::error::Error>> {
    use std::fmt::Write as _;
    std::fs::create_dir_all(dir)?;
    let g = &snap.grains;
    let n = g.len();
    let top =
        g.z.iter()
            .zip(&g.radius)
            .map(|(z, r)| z + r)
            .fold(0.0f64, f64::max);
    let base = snap.base.z0;
    let density = g.mass[0] / (std::f64::consts::PI * g.radius[0] * g.radius[0]);
    let mut data = format!(
        "silo settled column: {n} disks, L = {} cm (written by silo-dem's bench)\n\n{n} atoms\n1 atom types\n\n\
         0 {} xlo xhi\n{} {} ylo yhi\n-0.5 0.5 zlo zhi\n\nAtoms # sphere\n\n",
        model.width,
        model.width,
        base - 1.0,
        top + 1.0,
    );
    for i in 0..n {
        writeln!(
            data,
            "{} 1 {:.17e} {:.17e} {:.17e} {:.17e} 0",
            i + 1,
            2.0 * g.radius[i],
            density,
            g.x[i],
            g.z[i]
        )?;
    }
    data.push_str("\nVelocities\n\n");
    for i in 0..n {
        writeln!(
            data,
            "{} {:.17e} {:.17e} 0 0 0 {:.17e}",
            i + 1,
            g.vx[i],
            g.vz[i],
            g.omega[i]
        )?;
    }
    std::fs::write(dir.join("data.silo"), data)?;
    let l = &model.law;
    let law = |mu: f64| {
        format!(
            "hooke {:.17e} {:.17e} tangential linear_history {:.17e} {:.17e} {} damping velocity limit_damping",
            l.k_n,
            l.gamma_n,
            l.k_s,
            l.gamma_s / l.gamma_n,
            mu
        )
    };
    let input = format!(
        "# The settled column of silo-dem's bench, same law, same step, same skin.\n\
         # mpirun -np 2 lmp -in in.silo -log none   (run in this folder)\n\
         units cgs\ndimension 2\nboundary f f p\natom_style sphere\ncomm_modify vel yes\n\
         read_data data.silo\nbalance 1.0 shift y 20 1.0\nset group all density/disc {density}\n\
         pair_style granular\npair_coeff * * {}\n\
         fix walls all wall/gran granular {} xplane 0.0 {}\n\
         fix base all wall/gran granular {} yplane {base} NULL\n\
         fix grav all gravity {} vector 0 -1 0\nfix move all nve/sphere disc\nfix flat all enforce2d\n\
         neighbor {} bin\nneigh_modify delay 0 every 1 check yes\ntimestep {:.17e}\n\
         thermo 0\nrun 200\nrun {steps}\n",
        law(model.mu),
        law(model.mu_w),
        model.width,
        law(model.mu_w),
        model.gravity,
        model.skin,
        model.dt,
    );
    std::fs::write(dir.join("in.silo"), input)?;
    Ok(())
}
