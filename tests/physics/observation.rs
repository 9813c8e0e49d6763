//! Observation never changes a trajectory (issue 13): probes of every kind at odd cadences and
//! a read-only hook, on a settle stage that ends on its kinetic-energy condition and on the
//! lowering after it, leave the final state, the step count and the settle stage's end bitwise
//! where a run with no probes and no hooks leaves them.

use silo_dem::run::{HookActions, HookView, Hooks, MemorySink, Summary, run};
use silo_dem::{Snapshot, init};
use silo_plan::{Hook, HookPoint, Plan, Probe, ProbeKind, Stage, StageKind, StressAssignment};
use silo_tests::{column_plan, for_each_backend, make_backend};

/// 120 grains in a 6 cm silo, thrown at 5 cm/s, settling until KE < 50 erg (checked every 1 000
/// steps; reached well before the 0.5 s limit), then 6 000 steps of lowering.
fn plan() -> Plan {
    let mut p = column_plan(120, 6.0, 0.5, 3);
    if let StageKind::Fill(f) = &mut p.stages[0].kind {
        f.speed = 5.0;
    }
    p.stages[1].kind = StageKind::Settle(silo_plan::Settle {
        kinetic_energy_below: Some(50.0),
        max_time: 0.5,
        check_every: 1000,
    });
    p.stages.push(Stage {
        name: "lower".into(),
        kind: StageKind::Lower(silo_plan::Lower {
            base_velocity: -0.5,
            duration: 6000.0 * p.integrator.dt,
        }),
        probes: vec![],
    });
    p
}

/// Every probe kind, each at its own odd cadence, in `stage`.
fn all_probes() -> Vec<Probe> {
    let kinds = [
        ProbeKind::WallForces,
        ProbeKind::WallProfile { bin: 1.0 },
        ProbeKind::StressField {
            cells_across: 3,
            assignment: StressAssignment::Branch,
        },
        ProbeKind::StressField {
            cells_across: 4,
            assignment: StressAssignment::ContactPoint,
        },
        ProbeKind::WallForceDistribution,
        ProbeKind::Psi6,
        ProbeKind::Snapshot,
    ];
    kinds
        .into_iter()
        .zip([7, 13, 101, 333, 59, 997, 1999])
        .map(|(kind, every)| Probe { kind, every })
        .collect()
}

/// A hook that reads everything it is shown and asks for nothing.
struct Reader(usize);

impl Hooks for Reader {
    fn call(&mut self, _hook: usize, view: &HookView) -> silo_dem::Result<HookActions> {
        assert!(view.obs.kinetic_energy.is_finite());
        self.0 += 1;
        Ok(HookActions::default())
    }
}

fn observe_everything(mut p: Plan) -> Plan {
    for si in 1..p.stages.len() {
        p.stages[si].probes = all_probes();
    }
    for (point, every) in [
        (HookPoint::Sample, 11),
        (HookPoint::StageStart, 1),
        (HookPoint::StageEnd, 1),
    ] {
        p.hooks.push(Hook {
            point,
            stage: None,
            every,
            source: String::new(),
            origin: "test".into(),
        });
    }
    p
}

fn run_plan(kind: &str, plan: &Plan, hooks: &mut dyn Hooks) -> (MemorySink, Summary, Snapshot) {
    let model = silo_dem::Model::from_plan(plan).unwrap();
    let mut b = make_backend(kind, model, &init::initial_snapshot(plan).unwrap(), 2).unwrap();
    let mut sink = MemorySink::default();
    let s = run(plan, b.as_mut(), &mut sink, hooks, &mut ()).unwrap();
    (sink, s, b.download().unwrap())
}

/// The step at which the lowering stage started: the settle stage's end.
fn settle_end(sink: &MemorySink) -> u64 {
    sink.samples
        .iter()
        .find(|(stage, _, _)| stage == "lower")
        .map(|(_, _, o)| o.step)
        .expect("the lowering was sampled")
}

#[test]
fn probes_and_hooks_never_change_the_trajectory() {
    for_each_backend(|kind| {
        let bare = plan();
        let (_, s0, end0) = run_plan(kind, &bare, &mut ());
        let watched = observe_everything(bare.clone());
        let mut reader = Reader(0);
        let (sink, s1, end1) = run_plan(kind, &watched, &mut reader);
        let lower_steps = 6000;
        let settle_steps = s0.steps - lower_steps;
        let limit = (0.5 / bare.integrator.dt).round() as u64;
        assert!(
            settle_steps < limit,
            "{kind}: the settle stage ran to its time limit ({settle_steps} steps): the test \
             must end it on its condition"
        );
        assert_eq!(
            settle_steps % 1000,
            0,
            "{kind}: the condition is tested only every 1 000 steps"
        );
        assert_eq!(
            s1.steps, s0.steps,
            "{kind}: probes moved the end of the run"
        );
        // The lowering's first wall_forces sample is 7 steps into it.
        assert_eq!(settle_end(&sink), settle_steps + 7, "{kind}");
        assert!(reader.0 > 100, "{kind}: the hook ran {} times", reader.0);
        assert!(
            end0 == end1,
            "{kind}: probes and a read-only hook changed the final state"
        );
        assert_eq!(s1.kinetic_energy.to_bits(), s0.kinetic_energy.to_bits());
    });
}
