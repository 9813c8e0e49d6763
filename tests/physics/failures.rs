//! Bad input fails loudly and precisely: the engine reports what, where and when, never panics
//! and never propagates NaN silently.

use silo_dem::{DemError, Model, Snapshot};
use silo_plan::Plan;
use silo_tests::{disks, for_each_backend, make_backend};

fn two_disks(plan: &Plan, gap: f64) -> Snapshot {
    let r = plan.grains.radius_mean;
    disks(
        plan,
        &[
            (10.0 - r - gap / 2.0, 5.0, 0.0, 0.0),
            (10.0 + r + gap / 2.0, 5.0, 0.0, 0.0),
        ],
    )
}

fn no_gravity_plan(dt_fraction: f64) -> (Plan, Model) {
    let mut plan = Plan::paper(2, 1);
    plan.gravity = 0.0;
    plan.grains.radius_half_width = 0.0;
    plan.integrator.dt = plan.contact.t_coll * dt_fraction;
    let model = Model::from_plan(&plan).unwrap();
    (plan, model)
}

/// Two disks overlapping by 0.8 R push each other at a = k_n ξ/m ≈ 2e8 cm/s²; with
/// dt = t_coll/4 the first step alone moves them ½ a dt² ≈ 0.06 cm, more than half the skin
/// (0.05 cm), which would let the Verlet list miss contacts: the step is refused with
/// `TooFast`, naming the step and a grain.
#[test]
fn a_step_too_large_for_the_speed_is_refused() {
    let (plan, model) = no_gravity_plan(0.25);
    for_each_backend(|kind| {
        let mut b = make_backend(kind, model, &two_disks(&plan, -0.4), 1).unwrap();
        match b.advance(10) {
            Err(DemError::TooFast { step, grain, .. }) => {
                assert!(step == 1 && grain < 2, "{kind}: step {step}, grain {grain}");
            }
            other => panic!("{kind}: expected TooFast, got {other:?}"),
        }
    });
}

/// A NaN in the state is caught before it spreads (at upload, when the neighbour list is
/// built from the predicted centres), with the grain named.
#[test]
fn a_non_finite_state_is_reported_with_step_and_grain() {
    let (plan, model) = no_gravity_plan(1.0 / 150.0);
    for_each_backend(|kind| {
        let mut s = two_disks(&plan, 0.2);
        s.grains.vx[1] = f64::NAN;
        let result = make_backend(kind, model, &s, 1).and_then(|mut b| b.advance(5));
        match result {
            Err(DemError::NonFinite { grain: 1, .. }) => {}
            other => panic!("{kind}: expected NonFinite for grain 1, got {other:?}"),
        }
    });
}

/// A state whose arrays disagree in length, or whose radius exceeds the model's, is refused
/// at upload with a message, not a panic.
#[test]
fn inconsistent_states_are_refused_at_upload() {
    let (plan, model) = no_gravity_plan(1.0 / 150.0);
    for_each_backend(|kind| {
        let mut s = two_disks(&plan, 0.2);
        s.grains.vz.pop();
        assert!(
            matches!(
                make_backend(kind, model, &s, 1),
                Err(DemError::StateMismatch(_))
            ),
            "{kind}"
        );
        let mut s = two_disks(&plan, 0.2);
        s.grains.radius[0] = 5.0;
        assert!(make_backend(kind, model, &s, 1).is_err(), "{kind}");
    });
}
