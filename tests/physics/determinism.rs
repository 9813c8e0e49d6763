//! Determinism: thread count, seeds, and bitwise resumption from a downloaded state.

use silo_dem::{Model, Snapshot, init};
use silo_tests::{column_plan, for_each_backend, make_backend};

/// 2 000 grains thrown at 50 cm/s from a compact lattice: they collide within a few
/// thousand steps, so contacts, histories and list rebuilds are all exercised.
fn agitated(seed: u64) -> silo_plan::Plan {
    let mut plan = column_plan(2000, 20.0, 0.6, seed);
    if let silo_plan::StageKind::Fill(f) = &mut plan.stages[0].kind {
        f.speed = 50.0;
    }
    plan
}

fn run(kind: &str, seed: u64, threads: usize, steps: u64) -> Snapshot {
    let plan = agitated(seed);
    let model = Model::from_plan(&plan).unwrap();
    let mut b = make_backend(
        kind,
        model,
        &init::initial_snapshot(&plan).unwrap(),
        threads,
    )
    .unwrap();
    b.advance(steps).unwrap();
    b.download().unwrap()
}

/// Test 8: each grain gathers its own contacts in a canonical order and reductions run in a
/// fixed order, so 1 and 2 threads give bitwise the same state after 10 000 steps (grains
/// falling and colliding); another seed gives another packing.
#[test]
fn same_seed_same_state_at_any_thread_count() {
    for_each_backend(|kind| {
        let one = run(kind, 1, 1, 10_000);
        let two = run(kind, 1, 2, 10_000);
        assert!(one == two, "{kind}: 1 and 2 threads differ");
        assert!(
            !one.history.pairs.is_empty(),
            "no contacts formed: the test would prove nothing"
        );
        let other = run(kind, 2, 2, 10_000);
        assert_ne!(one.grains.x, other.grains.x);
        assert_ne!(one.grains.radius, other.grains.radius);
    });
}

/// Downloading the state (through JSON, as a checkpoint would) and uploading it into a new
/// backend continues bitwise identically: the neighbour list is rebuilt at another time, but
/// forces are summed in partner order, so that cannot matter.
#[test]
fn resumed_run_is_bitwise_identical() {
    for_each_backend(|kind| {
        let plan = agitated(4);
        let model = Model::from_plan(&plan).unwrap();
        let mut a = make_backend(kind, model, &init::initial_snapshot(&plan).unwrap(), 2).unwrap();
        a.advance(6000).unwrap();
        let mid: Snapshot =
            serde_json::from_str(&serde_json::to_string(&a.download().unwrap()).unwrap()).unwrap();
        a.advance(6000).unwrap();
        let mut b = make_backend(kind, model, &mid, 1).unwrap();
        b.advance(6000).unwrap();
        assert!(
            a.download().unwrap() == b.download().unwrap(),
            "{kind}: resumed run diverged"
        );
    });
}
