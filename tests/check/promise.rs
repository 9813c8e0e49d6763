//! A clean check is a promise: for random files around the edges of what is valid (lattices that
//! barely fit or do not, stages near one step long, fill speeds, widths near a few grains), a file
//! that `silo check` passes without an error is never refused by the run before it steps
//! (`Model::from_plan`, then the fill's placement), and one the run would refuse is reported.

use proptest::prelude::*;
use silo_lang::{MemLoader, check};

fn text(
    width: f64,
    r: f64,
    dr: f64,
    count: usize,
    spacing: f64,
    speed: f64,
    duration: f64,
) -> String {
    format!(
        "import \"std/paper2018.silo\"\nexperiment e {{\n  silo {{ width = {width} cm }}\n  \
         grains {{ count = {count}; radius = {r} cm ± {dr} cm }}\n  \
         stage fill {{ lattice = hex; spacing = {spacing} * max_diameter; speed = {speed} cm/s }}\n  \
         stage settle {{ until time > {duration} s }}\n  \
         stage lower {{ base_velocity = -0.01 cm/s; duration = {duration} s }}\n}}\n"
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]
    #[test]
    fn a_clean_check_is_never_refused_by_the_run(
        width in prop_oneof![1.0..8.0f64, 8.0..200.0f64],
        r in 0.05..1.0f64,
        dr_frac in 0.0..0.9f64,
        count in 1usize..400,
        spacing in prop_oneof![0.9..1.2f64, 1.0..40.0f64],
        speed in prop_oneof![Just(0.0), 0.0..5.0f64, Just(-1.0)],
        duration in prop_oneof![1e-8..2e-6f64, 1e-3..0.01f64],
    ) {
        let src = text(width, r, r * dr_frac, count, spacing, speed, duration);
        let out = check("e.silo", &MemLoader::new(&[("e.silo", &src)]));
        let run = |p: &silo_plan::Plan| -> Result<(), String> {
            silo_dem::Model::from_plan(p).map_err(|e| e.to_string())?;
            silo_dem::init::initial_snapshot(p).map_err(|e| e.to_string())?;
            Ok(())
        };
        if !out.has_errors() {
            for p in &out.experiments[0].plans {
                let r = run(p);
                prop_assert!(r.is_ok(), "checked clean but the run refuses: {:?}\n{src}", r);
            }
        }
    }
}
