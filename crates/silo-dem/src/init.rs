//! Initial states: the paper's hexagonal lattice with random radii and random initial
//! velocity directions (paper §III), drawn from one portable seeded generator.

use crate::error::{DemError, Result};
use crate::state::{BaseMotion, ContactHistory, GrainState, Snapshot};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use silo_plan::{Fill, Grains, Lattice, Plan, StageKind};
use std::f64::consts::PI;

/// Builds the initial state: grains on a hexagonal lattice of spacing
/// `spacing_factor × 2(R_ave + ΔR)`, rows filling upward from the base at `base_z`, each row
/// centred in [0, L]; radius R = R_ave + a·ΔR with a ~ U(−1, 1); speed v0 in a direction
/// φ ~ U(0, 2π); no spin.
///
/// Random numbers come from ChaCha8 seeded with `seed` and are drawn per grain in index order:
/// first a, then φ. The same seed gives the same grains on every machine and backend.
pub fn hex_lattice(
    grains: &Grains,
    fill: &Fill,
    width: f64,
    base_z: f64,
    seed: u64,
) -> Result<GrainState> {
    let Lattice::Hex = fill.lattice;
    let n = grains.count;
    let r_max = grains.radius_max();
    if !(fill.speed >= 0.0 && fill.speed.is_finite()) {
        return Err(DemError::InvalidParameter {
            name: "fill.speed",
            value: fill.speed,
            reason: "must be a finite number ≥ 0".into(),
        });
    }
    // The lattice's geometry (the one test of whether it fits, which `silo check` runs too).
    let (s, n_even, n_odd) = fill.rows(width, r_max, n).map_err(DemError::Placement)?;
    let usable = width - 2.0 * r_max;
    let x_even = r_max + 0.5 * (usable - (n_even - 1) as f64 * s);
    let row_dz = s * 3f64.sqrt() / 2.0;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut st = GrainState::default();
    let mut row = 0usize;
    while st.len() < n {
        let in_row = if row.is_multiple_of(2) { n_even } else { n_odd };
        let x0 = x_even + if row.is_multiple_of(2) { 0.0 } else { 0.5 * s };
        let z = base_z + 0.5 * s + row as f64 * row_dz;
        for k in 0..in_row {
            if st.len() == n {
                break;
            }
            let a: f64 = rng.random_range(-1.0..1.0);
            let phi: f64 = rng.random_range(0.0..(2.0 * PI));
            let r = grains.radius_mean + a * grains.radius_half_width;
            let m = grains.density * PI * r * r;
            st.x.push(x0 + k as f64 * s);
            st.z.push(z);
            st.theta.push(0.0);
            st.vx.push(fill.speed * phi.cos());
            st.vz.push(fill.speed * phi.sin());
            st.omega.push(0.0);
            st.ax.push(0.0);
            st.az.push(0.0);
            st.alpha.push(0.0);
            st.radius.push(r);
            st.mass.push(m);
            st.inertia.push(0.5 * m * r * r);
        }
        row += 1;
    }
    Ok(st)
}

/// The initial snapshot of a plan: its first stage must be a fill. The lattice has no
/// contacts, so a(0) = −g ẑ; the base is at rest at `silo.base_height`.
pub fn initial_snapshot(plan: &Plan) -> Result<Snapshot> {
    let fill = match plan.stages.first().map(|s| &s.kind) {
        Some(StageKind::Fill(f)) => f,
        _ => {
            return Err(DemError::Placement(
                "the first stage must be a fill stage that places the grains".into(),
            ));
        }
    };
    let z0 = plan.silo.base_height;
    let mut grains = hex_lattice(&plan.grains, fill, plan.silo.width, z0, plan.seed)?;
    for a in grains.az.iter_mut() {
        *a = -plan.gravity;
    }
    Ok(Snapshot {
        step: 0,
        time: 0.0,
        base: BaseMotion::at_rest(z0, 0),
        grains,
        history: ContactHistory::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grains(n: usize) -> Grains {
        Grains {
            count: n,
            radius_mean: 0.5,
            radius_half_width: 0.1,
            density: 4.0,
            friction: 0.6,
        }
    }
    fn fill() -> Fill {
        Fill {
            lattice: Lattice::Hex,
            spacing_factor: 1.05,
            speed: 1.0,
        }
    }

    /// No two grains overlap, all lie inside the walls and above the base, radii lie in
    /// [R_ave − ΔR, R_ave + ΔR], speeds equal v0.
    #[test]
    fn lattice_is_valid() {
        let st = hex_lattice(&grains(500), &fill(), 20.0, 0.0, 3).unwrap();
        assert_eq!(st.len(), 500);
        for i in 0..st.len() {
            let r = st.radius[i];
            assert!((0.4..=0.6).contains(&r));
            assert!(st.x[i] - r >= 0.0 && st.x[i] + r <= 20.0 && st.z[i] - r >= 0.0);
            assert!(((st.vx[i].hypot(st.vz[i])) - 1.0).abs() < 1e-12);
            for j in 0..i {
                let d = (st.x[i] - st.x[j]).hypot(st.z[i] - st.z[j]);
                assert!(d > st.radius[i] + st.radius[j], "{i} and {j} overlap");
            }
        }
    }

    #[test]
    fn seeds_are_reproducible_and_distinct() {
        let a = hex_lattice(&grains(100), &fill(), 20.0, 0.0, 1).unwrap();
        let b = hex_lattice(&grains(100), &fill(), 20.0, 0.0, 1).unwrap();
        let c = hex_lattice(&grains(100), &fill(), 20.0, 0.0, 2).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.radius, c.radius);
    }

    #[test]
    fn rejects_overlapping_spacing() {
        let mut f = fill();
        f.spacing_factor = 0.9;
        assert!(matches!(
            hex_lattice(&grains(10), &f, 20.0, 0.0, 1),
            Err(DemError::Placement(_))
        ));
    }
}
