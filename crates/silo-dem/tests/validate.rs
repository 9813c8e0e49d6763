//! One home for what a valid plan is: for random plans, extreme and non-finite values included,
//! the engine (`Model::from_plan`) refuses a plan exactly when `Plan::validate` reports a
//! violation — the rule `silo check` reports at the `.silo` key — and names the same field.

use proptest::prelude::*;
use silo_dem::{DemError, Model};
use silo_plan::Plan;

fn wild() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -2.0..100.0f64,
        1 => Just(0.0),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(f64::NAN),
        1 => Just(1e308),
        1 => Just(-1e-300),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]
    #[test]
    fn engine_refuses_exactly_what_validate_reports(
        vals in proptest::collection::vec(wild(), 14),
        count in prop_oneof![Just(0usize), 1usize..5000, Just(200_000_000usize)],
        overrides in proptest::collection::vec(any::<bool>(), 4),
    ) {
        let mut p = Plan::paper(100, 1);
        p.grains.count = count;
        // Each field either keeps the paper's value or takes a wild one.
        let pick = |i: usize, paper: f64| if vals[i] > 50.0 { paper } else { vals[i] };
        p.grains.radius_mean = pick(0, p.grains.radius_mean);
        p.grains.radius_half_width = pick(1, p.grains.radius_half_width);
        p.grains.density = pick(2, p.grains.density);
        p.grains.friction = pick(3, p.grains.friction);
        p.silo.wall_friction = pick(4, p.silo.wall_friction);
        p.silo.width = pick(5, p.silo.width);
        p.contact.t_coll = pick(6, p.contact.t_coll);
        p.contact.restitution = pick(7, p.contact.restitution);
        p.integrator.dt = pick(8, p.integrator.dt);
        p.gravity = pick(9, p.gravity);
        p.neighbor.skin_factor = pick(10, p.neighbor.skin_factor);
        if overrides[0] { p.contact.k_n = Some(vals[11]); }
        if overrides[1] { p.contact.k_s = Some(vals[12]); }
        if overrides[2] { p.contact.gamma_n = Some(vals[13]); }
        if overrides[3] { p.contact.gamma_s = Some(vals[13] * 5.0); }
        let violations = p.validate();
        match Model::from_plan(&p) {
            Ok(_) => prop_assert!(violations.is_empty(), "engine accepted {violations:?}"),
            Err(DemError::InvalidParameter { name, .. }) => {
                prop_assert!(!violations.is_empty(), "engine refused `{name}`, validate saw nothing");
                prop_assert_eq!(name, violations[0].key);
            }
            Err(e) => prop_assert!(false, "unexpected error {e}"),
        }
    }
}
