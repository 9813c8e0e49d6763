//! Ensembles (issue 5): the points of a sweep driven each by its own run driver, stepped in
//! lockstep as silos of one group, end exactly where each ends alone — samples, summary and
//! final state bitwise — even when their stages end at different steps. Run on the CPU group
//! always, and on the CUDA ensemble where a GPU is present.

use silo_dem::run::{MemorySink, Summary, run};
use silo_dem::{Backend, CpuBackend, CpuGroup, Group, Lockstep, Model, Snapshot, init};
use silo_plan::{Plan, Probe, ProbeKind, Stage, StageKind, StressAssignment};
use silo_tests::{backend_kinds, column_plan};

/// Three small points whose settle stages end at different steps (one at its first check by
/// a KE threshold, two at different maximum times; one has more grains), then lower their
/// base, sampling forces, stresses and ψ6.
fn points() -> Vec<Plan> {
    [
        (150, 1, Some(1e9), 0.05),
        (200, 2, None, 0.08),
        (150, 3, Some(1e-9), 0.06),
    ]
    .iter()
    .map(|&(n, seed, ke, max_time)| {
        let mut p = column_plan(n, 10.0, 0.5, seed);
        if let StageKind::Fill(f) = &mut p.stages[0].kind {
            f.speed = 20.0;
        }
        p.stages[1].kind = StageKind::Settle(silo_plan::Settle {
            kinetic_energy_below: ke,
            max_time,
            check_every: 500,
        });
        p.stages[1].probes = vec![Probe {
            kind: ProbeKind::WallForces,
            every: 700,
        }];
        p.stages.push(Stage {
            name: "lower".into(),
            kind: StageKind::Lower(silo_plan::Lower {
                base_velocity: -0.5,
                duration: 0.02,
            }),
            probes: vec![
                Probe {
                    kind: ProbeKind::WallForces,
                    every: 300,
                },
                Probe {
                    kind: ProbeKind::StressField {
                        cells_across: 5,
                        assignment: StressAssignment::Branch,
                    },
                    every: 1000,
                },
                Probe {
                    kind: ProbeKind::Psi6,
                    every: 1000,
                },
            ],
        });
        p
    })
    .collect()
}

fn run_alone(plan: &Plan, b: &mut dyn Backend) -> (MemorySink, Summary, Snapshot) {
    let mut sink = MemorySink::default();
    let s = run(plan, b, &mut sink, &mut (), &mut ()).unwrap();
    (sink, s, b.download().unwrap())
}

/// Each plan's model and fill.
fn models_and_starts(plans: &[Plan]) -> (Vec<Model>, Vec<Snapshot>) {
    plans
        .iter()
        .map(|p| {
            (
                Model::from_plan(p).unwrap(),
                init::initial_snapshot(p).unwrap(),
            )
        })
        .unzip()
}

/// The group of `kind` holding one silo per (model, start): "cuda" is the ensemble itself,
/// "cuda-compact" the group `silo run` uses, rebuilt without each point's silo at the first
/// advance after it left (SILO_CUDA_COMPACT=1).
fn group(kind: &str, models: &[Model], starts: &[Snapshot]) -> Box<dyn Group> {
    match kind {
        "cpu" => Box::new(CpuGroup::new(models, starts, 1).unwrap()),
        "cuda-compact" => Box::new(
            silo_cuda::CudaGroup::with_compaction(models, starts, 0, silo_cuda::Compaction::Always)
                .unwrap(),
        ),
        _ => Box::new(silo_cuda::CudaEnsemble::new(models, starts).unwrap()),
    }
}

/// The kinds of group: the backends', and where the GPU is, the compacted CUDA group too.
fn group_kinds() -> Vec<&'static str> {
    let mut kinds = backend_kinds();
    if kinds.contains(&"cuda") {
        kinds.push("cuda-compact");
    }
    kinds
}

/// A backend of `kind` holding one point alone.
fn alone(kind: &str, model: Model, start: &Snapshot) -> Box<dyn Backend> {
    match kind {
        "cpu" => Box::new(CpuBackend::new(model, start, 1).unwrap()),
        _ => Box::new(silo_cuda::CudaBackend::new(model, start).unwrap()),
    }
}

/// Runs `f` for every point at once, each on its own thread with its member of one group.
/// Also returns the group's timing (its compactions among it).
fn in_lockstep<T: Send>(
    group: Box<dyn Group>,
    plans: &[Plan],
    f: impl Fn(&Plan, &mut silo_dem::Member) -> T + Sync,
) -> (Vec<T>, silo_dem::Timing) {
    let members = Lockstep::members(group);
    let timing = members[0].timing();
    let f = &f;
    let out = std::thread::scope(|s| {
        let handles: Vec<_> = members
            .into_iter()
            .zip(plans)
            .map(|(mut m, plan)| s.spawn(move || f(plan, &mut m)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    (out, timing.timing().unwrap())
}

#[test]
fn ensemble_points_end_as_they_end_alone() {
    let plans = points();
    let (models, starts) = models_and_starts(&plans);
    for kind in group_kinds() {
        let (together, timing) = in_lockstep(group(kind, &models, &starts), &plans, |plan, m| {
            run_alone(plan, m)
        });
        let mut steps = Vec::new();
        for (k, plan) in plans.iter().enumerate() {
            let (sink, summary, end) = run_alone(plan, alone(kind, models[k], &starts[k]).as_mut());
            let (gs, gsum, gend) = &together[k];
            assert_eq!(
                &gs.samples, &sink.samples,
                "{kind} point {k}: samples differ"
            );
            assert_eq!(gsum, &summary, "{kind} point {k}: summaries differ");
            assert!(gend == &end, "{kind} point {k}: final states differ");
            assert!(
                sink.samples
                    .iter()
                    .any(|(_, p, _)| matches!(p, ProbeKind::StressField { .. }))
            );
            steps.push(summary.steps);
        }
        // The settle stages ended at different steps, so the lockstep had to split batches.
        assert!(steps.windows(2).any(|w| w[0] != w[1]), "{kind}: {steps:?}");
        // The points ended at different steps, so the compacted group was rebuilt without the
        // first to end while the others went on.
        if kind == "cuda-compact" {
            assert!(timing.compactions >= 1, "{kind}: {timing:?}");
        }
        eprintln!(
            "{kind}: 3 points in lockstep = alone, bitwise; steps {steps:?}; {} compactions",
            timing.compactions
        );
    }
}

/// A point that blows up (its base driven up into the grains at 2e4 cm/s, 0.014 cm a step: a
/// grain is squeezed out of the silo during the lowering) fails alone: it
/// gets its error after the samples it took before, leaves the group, and the other points
/// finish exactly as they do alone.
#[test]
fn a_failing_point_does_not_stop_the_others() {
    let mut plans = points();
    if let StageKind::Lower(l) = &mut plans[1].stages[2].kind {
        l.base_velocity = 2e4;
    }
    let (models, starts) = models_and_starts(&plans);
    for kind in group_kinds() {
        let (results, timing) = in_lockstep(group(kind, &models, &starts), &plans, |plan, m| {
            let mut sink = MemorySink::default();
            let r = run(plan, m, &mut sink, &mut (), &mut ());
            (sink, r)
        });
        eprintln!("{kind}: {} compactions", timing.compactions);
        let err = results[1].1.as_ref().expect_err("point 1 must fail");
        eprintln!("{kind}: point 1 failed with: {err}");
        // The failing point keeps every sample taken before its failure, as alone (its
        // wall forces are sampled inside the group's advances, not at wake-ups).
        let mut sink = MemorySink::default();
        let mut b = alone(kind, models[1], &starts[1]);
        let alone_err = run(&plans[1], b.as_mut(), &mut sink, &mut (), &mut ())
            .expect_err("point 1 fails alone too");
        assert_eq!(
            results[1].0.samples, sink.samples,
            "{kind}: the failing point's samples"
        );
        // The CPU stops at the step of the failure, so its message is the same. A GPU keeps
        // each silo's earliest error of each kind (its step, and the lowest grain at it), so
        // the kind, the grain and the step agree however the batches fell; only where an
        // escaped grain is now depends on where the batch ended (the message's parenthesis).
        if kind == "cpu" {
            assert_eq!(err.to_string(), alone_err.to_string(), "{kind}: its error");
        } else {
            let head = |e: &silo_dem::DemError| e.to_string().split(" (").next().map(str::to_owned);
            assert_eq!(
                head(err),
                head(&alone_err),
                "{kind}: its error ({err} / {alone_err})"
            );
        }
        assert!(
            sink.samples.iter().filter(|(s, _, _)| s == "lower").count() > 0,
            "{kind}: it sampled the lowering before failing: {err}"
        );
        for k in [0, 2] {
            let (sink, _, _) = run_alone(&plans[k], alone(kind, models[k], &starts[k]).as_mut());
            assert!(results[k].1.is_ok(), "{kind} point {k} completes");
            assert_eq!(results[k].0.samples, sink.samples, "{kind} point {k}");
        }
    }
}

/// The probes of a point in an ensemble (wall forces, stress field, ψ6) are sampled, and its
/// settle condition checked, inside the group's advances: the points' threads are woken only
/// at a met condition, a stage end or the longest batch (2 000 steps on the CPU, 20 000 to
/// 200 000 on a GPU), far fewer times than the group advances (616 advances in 77 batches on the CPU), and
/// the samples are those of the point alone (`ensemble_points_end_as_they_end_alone`). The
/// longest batches end at the same steps for every point (multiples of it in the run's steps,
/// not in each stage's): 91 batches when each point counted them from its own stage start.
#[test]
fn probe_samples_do_not_wake_the_points() {
    let plans = points();
    let (models, starts) = models_and_starts(&plans);
    for kind in backend_kinds() {
        let members = Lockstep::members(group(kind, &models, &starts));
        let timing = members[0].timing();
        std::thread::scope(|s| {
            for (mut m, plan) in members.into_iter().zip(&plans) {
                s.spawn(move || {
                    run(plan, &mut m, &mut MemorySink::default(), &mut (), &mut ()).unwrap()
                });
            }
        });
        let t = timing.timing().unwrap();
        eprintln!("{kind}: {}", t.summary());
        // Lowering 0.02 s = 3 000 steps (dt = 1e-4/15 s): forces every 300, the rest every 1 000.
        assert!(t.batches > 0 && t.advances > 0, "{kind}: {t:?}");
        assert!(
            7 * t.batches <= t.advances,
            "{kind}: {} batches for {} advances: the probes' samples woke the points",
            t.batches,
            t.advances
        );
    }
}

/// What a CUDA ensemble allocates for its own arrays (`CudaEnsemble::device_bytes`, which names
/// every field of the ensemble) stays under the per-grain arrays and cell grids of the estimate
/// `silo run` sizes its ensemble groups with (`silo_cuda::ENSEMBLE_BYTES_PER_GRAIN`; the rest of
/// it is an observation's buffers), plus 1 KiB a silo for its constants and records, and takes
/// at least the arrays: 48 paper columns of 4 000 grains as filled (a lattice above the packed
/// height), and 48 of 200 (few rows, the grid's margin a larger share). The driver's free memory
/// is not used: the suite's other tests share the card meanwhile. GPU only.
#[test]
fn an_ensemble_takes_no_more_memory_than_its_estimate() {
    if !backend_kinds().contains(&"cuda") {
        return;
    }
    for count in [4_000, 200] {
        let plans: Vec<Plan> = (0..48).map(|k| column_plan(count, 20.0, 0.5, k)).collect();
        let (models, starts) = models_and_starts(&plans);
        let n: usize = starts.iter().map(|s| s.grains.len()).sum();
        let e = silo_cuda::CudaEnsemble::new(&models, &starts).unwrap();
        let bytes = e.device_bytes();
        let per_grain =
            silo_cuda::ENSEMBLE_ARRAY_BYTES_PER_GRAIN + silo_cuda::ENSEMBLE_GRID_BYTES_PER_GRAIN;
        let bound = n * per_grain + 1024 * plans.len();
        eprintln!(
            "48 × {count} grains: {bytes} B = {:.0} B a grain (bound {per_grain} + 1 KiB a silo)",
            bytes as f64 / n as f64
        );
        assert!(bytes <= bound, "{bytes} B over the estimate {bound} B");
        assert!(
            bytes >= n * silo_cuda::ENSEMBLE_ARRAY_BYTES_PER_GRAIN,
            "{bytes} B, under the per-grain arrays alone: device_bytes misses buffers"
        );
    }
}

/// A silo switched off (a failed point's, still read for its failure record and summary) reads
/// the same state, labelled with the step at which it stopped, however far and by however many
/// steps the others go on (on the GPU the others' steps swap the position buffers).
#[test]
fn a_switched_off_silo_reads_the_same_however_the_others_step() {
    let plans = points();
    let (models, starts) = models_and_starts(&plans);
    let everything = silo_dem::ObserveRequest::everything();
    for kind in group_kinds() {
        let mut g = group(kind, &models, &starts);
        g.advance(100).unwrap();
        g.deactivate(1).unwrap();
        let first = (g.download(1).unwrap(), g.observe(1, &everything).unwrap());
        assert_eq!(first.0.step, starts[1].step + 100, "{kind}");
        assert_eq!(first.1.step, starts[1].step + 100, "{kind}");
        for steps in [1, 2, 1] {
            g.advance(steps).unwrap();
            let again = (g.download(1).unwrap(), g.observe(1, &everything).unwrap());
            assert!(
                again == first,
                "{kind}: silo 1 read differently after {steps} more steps of the others"
            );
        }
        assert_eq!(
            g.step(),
            starts[0].step + 104,
            "{kind}: the others stepped on"
        );
    }
}
