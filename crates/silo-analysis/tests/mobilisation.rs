//! The wall friction's mobilisation on real wall contacts (the committed μ = 0.6, N = 4 000 GPU
//! points): the per-contact table's signs are those the mobilisation reads (at the first sample
//! of the lowering the base's normal force plus the side walls' tangential forces carry the
//! column's weight, to 0.5 %), and the figures lie inside their bounds.

use silo_analysis::mobilisation::{BANDS, for_point};
use silo_analysis::{points, table};
use std::path::Path;

#[test]
fn wall_contacts_carry_the_weight_and_read_as_partly_mobilised() {
    let root =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/reproduction/data/gpu_mu06_n4000");
    let rows = points::load(&root).unwrap();
    assert_eq!(rows.len(), 3);
    for r in &rows {
        let dir = Path::new(&r.source).parent().unwrap();
        let path = dir.join("wall_forces.parquet");
        let t = table::read(&path).unwrap();
        let (step, wall) = (t.f("step", &path).unwrap(), t.s("wall", &path).unwrap());
        let (fnorm, ftan) = (
            t.f("normal", &path).unwrap(),
            t.f("tangential", &path).unwrap(),
        );
        let first = step.iter().copied().fold(f64::INFINITY, f64::min);
        let (mut carried, mut n) = (0.0, 0);
        for i in 0..t.rows {
            if step[i] == first {
                carried += if wall[i] == "base" { fnorm[i] } else { ftan[i] };
                n += 1;
            }
        }
        let weight = r.mass * r.gravity;
        assert!(n > 100);
        assert!(
            (carried / weight - 1.0).abs() < 5e-3,
            "{}: base + walls carry {carried} dyn of {weight}",
            dir.display()
        );
        let m = for_point(dir, r.wall_friction, r.column_height)
            .unwrap()
            .unwrap();
        assert!(
            m.all.signed > 0.0 && m.all.signed <= m.all.absolute,
            "{m:?}"
        );
        assert!(
            m.all.absolute <= 1.0 + 1e-9 && m.all.median <= 1.0 + 1e-9,
            "{m:?}"
        );
        assert!((0.0..=1.0).contains(&m.all.at_limit) && (0.0..=1.0).contains(&m.all.downward));
        assert_eq!(m.bands.len(), BANDS);
        let counted: usize = m.bands.iter().map(|b| b.contacts).sum();
        assert_eq!(counted, m.all.contacts);
        assert_eq!(m.early.contacts + m.late.contacts, m.all.contacts);
    }
}
