//! Backend parity (issue 5): the CUDA backend against the CPU reference, and an ensemble
//! against its silos run alone. Skipped cleanly without a GPU.

use silo_dem::{Backend, CpuBackend, Model, ObserveRequest, init};
use silo_plan::StressAssignment;
use silo_tests::{column_plan, cuda_device};

/// `count` grains in a 20 cm silo (μ = 0.6) filled at 50 cm/s, so that they collide at once.
fn falling_column(count: usize, seed: u64) -> silo_plan::Plan {
    let mut plan = column_plan(count, 20.0, 0.6, seed);
    if let silo_plan::StageKind::Fill(f) = &mut plan.stages[0].kind {
        f.speed = 50.0;
    }
    plan
}

/// Both backends do the same float64 operations in the same order (no contracted
/// multiply–adds, IEEE sqrt and division, partners summed in index order), so after 1 000
/// steps of a column settling under gravity positions agree to 1e−9 relative — in practice
/// bitwise — and the base force agrees within 0.1 %.
#[test]
fn cuda_matches_cpu() {
    if let Err(why) = cuda_device() {
        eprintln!("skipped: {why}");
        return;
    }
    let plan = falling_column(2000, 21);
    let model = Model::from_plan(&plan).unwrap();
    let start = init::initial_snapshot(&plan).unwrap();
    let mut cpu = CpuBackend::new(model, &start, 2).unwrap();
    let mut gpu = silo_cuda::CudaBackend::new(model, &start).unwrap();
    for _ in 0..30 {
        cpu.advance(1000).unwrap();
        gpu.advance(1000).unwrap();
    }
    let (a, b) = (cpu.download().unwrap(), gpu.download().unwrap());
    let mut worst = 0.0f64;
    for i in 0..a.grains.len() {
        let d = (a.grains.x[i] - b.grains.x[i])
            .abs()
            .max((a.grains.z[i] - b.grains.z[i]).abs());
        worst = worst.max(d / a.grains.z[i].abs().max(1.0));
    }
    let identical = a == b;
    eprintln!(
        "CPU vs CUDA after {} steps: worst relative position difference {worst:.3e}, bitwise identical: {identical}",
        a.step
    );
    // docs/architecture.md: --fmad=false makes the trajectories bitwise identical. Assert it.
    assert!(
        identical,
        "CPU and CUDA states differ (worst relative position difference {worst:e})"
    );
    let (oa, ob) = (
        cpu.observe(&ObserveRequest::default()).unwrap(),
        gpu.observe(&ObserveRequest::default()).unwrap(),
    );
    assert!(
        (oa.walls.base_normal - ob.walls.base_normal).abs()
            <= 1e-3 * oa.walls.base_normal.abs().max(1.0)
    );
    let (ca, cb) = (
        cpu.observe(&ObserveRequest {
            contacts: true,
            ..Default::default()
        })
        .unwrap(),
        gpu.observe(&ObserveRequest {
            contacts: true,
            ..Default::default()
        })
        .unwrap(),
    );
    assert_eq!(ca.contacts.unwrap().len(), cb.contacts.unwrap().len());
    measurements_agree(&mut cpu, &mut gpu, identical);
}

/// What an observation reports of the contacts is what the last step computed, each force
/// paired with the partner it was computed for — also when that step flagged a neighbour-list
/// rebuild, which both backends leave to the start of the next step (a rebuild reorders a
/// grain's list slots, and the records are per slot). A column filled at 300 cm/s, landing, is
/// observed after every one of 3 000 single steps, its lists rebuilt every few hundred steps or
/// sooner: the contact list (assembled on the host from the GPU's records) and the stress field
/// (reduced on the GPU) equal the CPU's bitwise at every step.
#[test]
fn observations_pair_each_force_with_its_partner_at_every_step() {
    const BULK: u64 = 4000;
    if let Err(why) = cuda_device() {
        eprintln!("skipped: {why}");
        return;
    }
    let mut plan = falling_column(400, 24);
    if let silo_plan::StageKind::Fill(f) = &mut plan.stages[0].kind {
        f.speed = 300.0;
    }
    let model = Model::from_plan(&plan).unwrap();
    let start = init::initial_snapshot(&plan).unwrap();
    let mut cpu = CpuBackend::new(model, &start, 1).unwrap();
    let mut gpu = silo_cuda::CudaBackend::new(model, &start).unwrap();
    let contacts = ObserveRequest {
        contacts: true,
        ..Default::default()
    };
    let stress = ObserveRequest {
        stress: Some((8, StressAssignment::Branch)),
        ..Default::default()
    };
    // Until the first grains land and press on one another.
    cpu.advance(BULK).unwrap();
    gpu.advance(BULK).unwrap();
    let before = cpu.download().unwrap().grains;
    let mut touching = 0;
    for step in 1..=3000 {
        cpu.advance(1).unwrap();
        gpu.advance(1).unwrap();
        let (a, b) = (
            cpu.observe(&contacts).unwrap(),
            gpu.observe(&contacts).unwrap(),
        );
        assert_eq!(a.contacts, b.contacts, "contacts after step {step}");
        let pairs = a.contacts.as_ref().map_or(0, |c| {
            c.iter()
                .filter(|r| matches!(r.partner, silo_dem::measure::Partner::Grain(_)))
                .count()
        });
        touching = touching.max(pairs);
        let (a, b) = (cpu.observe(&stress).unwrap(), gpu.observe(&stress).unwrap());
        assert_eq!(a.stress, b.stress, "stress field after step {step}");
    }
    // The lists were rebuilt many times: the fastest grain moved many half skins.
    let (a, end) = (before, cpu.download().unwrap().grains);
    let moved = (0..a.len())
        .map(|i| ((end.x[i] - a.x[i]).powi(2) + (end.z[i] - a.z[i]).powi(2)).sqrt())
        .fold(0.0f64, f64::max);
    let half_skin = 0.5 * model.skin;
    assert!(
        moved > 10.0 * half_skin && touching > 20,
        "moved {moved} cm (half skin {half_skin} cm), {touching} grain pairs touching"
    );
    eprintln!(
        "3 000 single steps: contacts and stress equal at every step; fastest grain moved {:.1} half skins; up to {touching} grain pairs touching",
        moved / half_skin
    );
}

/// The other Coulomb-cap rules (`contact.cap = clamp | freeze`, docs/model.md) reach the
/// kernels through the per-silo parameters: CPU and CUDA stay bitwise equal under each, and
/// the rule changes the trajectory (contacts do reach their cap while the column lands).
#[test]
fn cuda_matches_cpu_under_every_cap_rule() {
    if let Err(why) = cuda_device() {
        eprintln!("skipped: {why}");
        return;
    }
    let mut finals = Vec::new();
    for cap in silo_plan::CapRule::ALL {
        let mut plan = falling_column(1000, 22);
        plan.contact.cap = cap;
        let model = Model::from_plan(&plan).unwrap();
        let start = init::initial_snapshot(&plan).unwrap();
        let mut cpu = CpuBackend::new(model, &start, 2).unwrap();
        let mut gpu = silo_cuda::CudaBackend::new(model, &start).unwrap();
        for _ in 0..20 {
            cpu.advance(1000).unwrap();
            gpu.advance(1000).unwrap();
        }
        let (a, b) = (cpu.download().unwrap(), gpu.download().unwrap());
        assert!(a == b, "{cap:?}: CPU and CUDA states differ");
        finals.push(a);
    }
    assert!(
        finals[0] != finals[1] && finals[0] != finals[2],
        "the cap rule changed nothing"
    );
}

/// Every probe's request but the raw contact list, with the given stress rule.
fn measurement_request(assignment: StressAssignment) -> ObserveRequest {
    ObserveRequest {
        stress: Some((20, assignment)),
        wall_profile: Some(1.0),
        wall_contacts: true,
        psi6: true,
        contacts: false,
    }
}

/// The measurements reduced on the GPU (stress cells by both rules, wall profile, wall
/// contacts, ψ6) equal silo-dem's functions applied to the GPU's own contact records bitwise —
/// ψ6 to 1e−12, as CUDA's atan2/sincos are not glibc's — and the CPU backend's measurements
/// bitwise when the two trajectories are bitwise equal (else to 1e−9).
fn measurements_agree(cpu: &mut CpuBackend, gpu: &mut silo_cuda::CudaBackend, identical: bool) {
    for assignment in [StressAssignment::Branch, StressAssignment::ContactPoint] {
        let req = measurement_request(assignment);
        let on_gpu = gpu.observe(&req).unwrap();
        let reference = gpu.ensemble_mut().observe_host(0, &req).unwrap();
        let on_cpu = cpu.observe(&req).unwrap();
        let stress = on_gpu.stress.as_ref().unwrap();
        assert!(stress.szz.iter().any(|&v| v > 0.0), "an empty stress field");
        assert_eq!(
            on_gpu.stress, reference.stress,
            "{assignment:?} stress field"
        );
        assert_eq!(on_gpu.wall_profile, reference.wall_profile, "wall profile");
        assert_eq!(
            on_gpu.wall_contacts, reference.wall_contacts,
            "wall contacts"
        );
        let (pg, pr) = (on_gpu.psi6.unwrap(), reference.psi6.unwrap());
        assert_eq!(pg.contacts, pr.contacts);
        assert!((pg.global - pr.global).abs() <= 1e-12, "{pg:?} vs {pr:?}");
        assert!((pg.local - pr.local).abs() <= 1e-12, "{pg:?} vs {pr:?}");
        let close = |a: &[f64], b: &[f64]| {
            let scale = a.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-9 * scale)
        };
        let cs = on_cpu.stress.as_ref().unwrap();
        if identical {
            assert_eq!(on_gpu.stress, on_cpu.stress, "GPU vs CPU stress field");
            assert_eq!(on_gpu.wall_contacts, on_cpu.wall_contacts);
            assert_eq!(on_gpu.wall_profile, on_cpu.wall_profile);
        } else {
            assert!(close(&stress.szz, &cs.szz) && close(&stress.sxx, &cs.sxx));
        }
        let pc = on_cpu.psi6.unwrap();
        assert!((pg.global - pc.global).abs() <= 1e-9 && pg.contacts.abs_diff(pc.contacts) <= 1);
        eprintln!(
            "{assignment:?}: {} stress cells, {} wall contacts, psi6 {:.6} ({} contacts): GPU = host reference",
            stress.szz.len(),
            on_gpu.wall_contacts.as_ref().map_or(0, |w| w.len()),
            pg.global,
            pg.contacts
        );
    }
}

/// The models and initial states of `plans`, and one CUDA ensemble of them.
fn ensemble_of(
    plans: &[silo_plan::Plan],
) -> (Vec<Model>, Vec<silo_dem::Snapshot>, silo_cuda::CudaEnsemble) {
    let models: Vec<_> = plans.iter().map(|p| Model::from_plan(p).unwrap()).collect();
    let starts: Vec<_> = plans
        .iter()
        .map(|p| init::initial_snapshot(p).unwrap())
        .collect();
    let ens = silo_cuda::CudaEnsemble::new(&models, &starts).unwrap();
    (models, starts, ens)
}

/// Silos stepped together in one ensemble end where each ends alone, bitwise.
#[test]
fn ensemble_point_equals_point_alone() {
    if let Err(why) = cuda_device() {
        eprintln!("skipped: {why}");
        return;
    }
    let plans: Vec<_> = [(300, 0.6, 1), (500, 0.3, 2), (400, 0.0, 3)]
        .iter()
        .map(|&(n, mu, seed)| {
            let mut p = column_plan(n, 20.0, mu, seed);
            if let silo_plan::StageKind::Fill(f) = &mut p.stages[0].kind {
                f.speed = 30.0;
            }
            p
        })
        .collect();
    let (models, starts, mut ens) = ensemble_of(&plans);
    ens.set_base_velocity(1, -2.0).unwrap();
    ens.advance(5000).unwrap();
    // Every silo observed several ways at once (all kernels launched before any copy back):
    // each the same as observed alone, with contacts and host-path requests among them.
    let mut many = Vec::new();
    for s in 0..plans.len() {
        many.push((s, ObserveRequest::default()));
        many.push((s, measurement_request(StressAssignment::Branch)));
        many.push((s, measurement_request(StressAssignment::ContactPoint)));
        many.push((
            s,
            ObserveRequest {
                contacts: true,
                ..ObserveRequest::everything()
            },
        ));
    }
    let at_once = ens.observe_many(&many);
    for ((s, req), got) in many.iter().zip(at_once) {
        assert_eq!(
            got.unwrap(),
            ens.observe(*s, req).unwrap(),
            "silo {s}, {req:?}: observe_many differs from observe"
        );
    }
    assert!(ens.observe_many(&[(plans.len(), ObserveRequest::default())])[0].is_err());
    for s in 0..plans.len() {
        let mut alone = silo_cuda::CudaBackend::new(models[s], &starts[s]).unwrap();
        let mut cpu = CpuBackend::new(models[s], &starts[s], 1).unwrap();
        if s == 1 {
            alone.set_base_velocity(-2.0).unwrap();
            cpu.set_base_velocity(-2.0).unwrap();
        }
        alone.advance(5000).unwrap();
        cpu.advance(5000).unwrap();
        let req = measurement_request(StressAssignment::Branch);
        assert_eq!(
            ens.observe(s, &req).unwrap(),
            alone.observe(&req).unwrap(),
            "silo {s}: measurements in the ensemble differ from alone"
        );
        let got = ens.download(s).unwrap();
        assert!(
            got == alone.download().unwrap(),
            "silo {s} differs from its run alone"
        );
        eprintln!(
            "silo {s}: ensemble = alone on the GPU; = CPU bitwise: {}",
            got == cpu.download().unwrap()
        );
    }
}

/// A download gathered on the GPU first (SILO_CUDA_DOWNLOAD=packed) reads the same snapshot,
/// bit for bit, as one copied array by array and plane by plane — for every silo of an
/// ensemble, a switched-off one included — and that snapshot is the CPU's.
#[test]
fn a_download_is_the_same_packed_or_plane_by_plane() {
    if let Err(why) = cuda_device() {
        eprintln!("skipped: {why}");
        return;
    }
    let plans: Vec<_> = [(300, 1), (500, 2), (400, 3)]
        .iter()
        .map(|&(n, seed)| falling_column(n, seed))
        .collect();
    let (models, starts, mut ens) = ensemble_of(&plans);
    ens.advance(3000).unwrap();
    ens.deactivate(1).unwrap();
    ens.advance(1001).unwrap();
    for s in 0..plans.len() {
        let planes = ens.download_with(s, false).unwrap();
        let packed = ens.download_with(s, true).unwrap();
        assert!(
            !planes.history.pairs.is_empty(),
            "silo {s}: a settling column has contacts"
        );
        assert_eq!(packed, planes, "silo {s}: packed against plane by plane");
        let mut cpu = CpuBackend::new(models[s], &starts[s], 1).unwrap();
        cpu.advance(if s == 1 { 3000 } else { 4001 }).unwrap();
        assert_eq!(packed, cpu.download().unwrap(), "silo {s}: GPU against CPU");
    }
    assert!(ens.download_with(plans.len(), true).is_err());
}
