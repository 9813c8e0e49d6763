//! Settled columns: force balance with and without friction (the Janssen effect), kinetic
//! energy decay, the stress tensor, and the moving base.

use silo_dem::measure::{ContactRecord, Partner};
use silo_dem::{Backend, Model, ObserveRequest, Snapshot, init};
use silo_plan::{Plan, StressAssignment};
use silo_tests::{column_plan, for_each_backend, make_backend, settle, weight};
use std::sync::OnceLock;

/// A settled column: plan, model and state, settled once per test binary and backend kind.
struct Settled {
    plan: Plan,
    model: Model,
    state: Snapshot,
}

/// Settles `plan` until the kinetic energy is below `ke_per_scale` × N·m_ave·g·R_ave.
fn settled(plan: Plan, ke_per_scale: f64, max_time: f64) -> Settled {
    let model = Model::from_plan(&plan).unwrap();
    let scale =
        plan.grains.count as f64 * plan.grains.mass_ave() * plan.gravity * plan.grains.radius_mean;
    let mut b = make_backend("cpu", model, &init::initial_snapshot(&plan).unwrap(), 0).unwrap();
    let max_steps = (max_time / model.dt) as u64;
    let ke = settle(b.as_mut(), ke_per_scale * scale, max_steps, 20_000).unwrap();
    assert!(
        ke < ke_per_scale * scale,
        "did not settle within {max_time} s: KE = {ke} erg"
    );
    Settled {
        plan,
        model,
        state: b.download().unwrap(),
    }
}

/// 2 000 grains, μ = μ_w = 0.6, L = 20 cm (the paper's reference material).
fn frictional_2000() -> &'static Settled {
    static S: OnceLock<Settled> = OnceLock::new();
    S.get_or_init(|| settled(column_plan(2000, 20.0, 0.6, 11), 1e-8, 3.0))
}

/// Mean over `samples` observations `every` steps apart.
fn mean_walls(b: &mut dyn Backend, samples: usize, every: u64) -> silo_dem::measure::WallForces {
    let mut m = silo_dem::measure::WallForces::default();
    for _ in 0..samples {
        b.advance(every).unwrap();
        let w = b.observe(&ObserveRequest::default()).unwrap().walls;
        m.base_normal += w.base_normal / samples as f64;
        m.base_tangential += w.base_tangential / samples as f64;
        m.left_normal += w.left_normal / samples as f64;
        m.left_tangential += w.left_tangential / samples as f64;
        m.right_normal += w.right_normal / samples as f64;
        m.right_tangential += w.right_tangential / samples as f64;
    }
    m
}

/// Test 4: without friction (μ = μ_w = 0) the walls can carry no weight, so a static column
/// rests entirely on the base: base force = Σ m g within 0.5 %, wall tangential forces below
/// 1e−3 of the weight.
#[test]
fn frictionless_column_rests_on_its_base() {
    let s = settled(column_plan(500, 20.0, 0.0, 5), 1e-8, 3.0);
    for_each_backend(|kind| {
        let mut b = make_backend(kind, s.model, &s.state, 0).unwrap();
        let w = weight(&s.state, s.plan.gravity);
        let f = mean_walls(b.as_mut(), 10, 1000);
        assert!(
            (f.base_normal / w - 1.0).abs() < 0.005,
            "{kind}: base {} dyn, weight {w} dyn",
            f.base_normal
        );
        assert!(
            f.left_tangential.abs() < 1e-3 * w && f.right_tangential.abs() < 1e-3 * w,
            "{kind}: {f:?}"
        );
    });
}

/// Test 5: with friction the static column is held by the base and by wall friction:
/// base normal + left and right wall tangential (vertical) forces = Σ m g within 1 %, and the
/// walls carry a clearly positive share: more than 10 % (the Janssen effect; ~16 % for this
/// column, five widths tall, settled by gravity alone — lowering the base mobilises more
/// wall friction, paper fig. 2 — while without friction it is < 0.1 %, test 4).
#[test]
fn frictional_column_shares_its_weight_with_the_walls() {
    let s = frictional_2000();
    for_each_backend(|kind| {
        let mut b = make_backend(kind, s.model, &s.state, 0).unwrap();
        let w = weight(&s.state, s.plan.gravity);
        let f = mean_walls(b.as_mut(), 10, 1000);
        let walls = f.left_tangential + f.right_tangential;
        let total = f.base_normal + walls;
        eprintln!(
            "{kind}: base {:.5e} + walls {walls:.5e} = {total:.5e} dyn, weight {w:.5e} dyn",
            f.base_normal
        );
        assert!(
            (total / w - 1.0).abs() < 0.01,
            "{kind}: base {} + walls {walls} vs weight {w}",
            f.base_normal
        );
        assert!(
            walls > 0.1 * w,
            "{kind}: walls carry only {:.1} % of the weight",
            100.0 * walls / w
        );
    });
}

/// Kinetic energy of the grains with at least two contacts, i.e. excluding rattlers [erg].
fn caged_kinetic_energy(b: &mut dyn Backend) -> (f64, usize) {
    let o = b
        .observe(&ObserveRequest {
            contacts: true,
            ..Default::default()
        })
        .unwrap();
    let g = b.download().unwrap().grains;
    let mut touching = vec![0u32; g.len()];
    for c in o.contacts.as_ref().unwrap() {
        touching[c.grain as usize] += 1;
        if let Partner::Grain(j) = c.partner {
            touching[j as usize] += 1;
        }
    }
    let mut ke = 0.0;
    let mut rattlers = 0;
    for (i, &t) in touching.iter().enumerate() {
        if t >= 2 {
            ke += 0.5 * g.mass[i] * (g.vx[i] * g.vx[i] + g.vz[i] * g.vz[i])
                + 0.5 * g.inertia[i] * g.omega[i] * g.omega[i];
        } else {
            rattlers += 1;
        }
    }
    (ke, rattlers)
}

/// Test 6: a settled pile keeps losing kinetic energy through the dashpots: the kinetic energy
/// of its caged grains falls below 1e−10 of N·m_ave·g·R_ave (the paper reports ~1e−19 J after
/// ~1e6 steps). Rattlers — grains with fewer than two contacts — are excluded and must be
/// rare (< 5 %; random 2D packings hold a few per cent): a lone disk rolling on the flat base in a gap next to a wall is a zero mode of
/// this model (no rolling resistance) and keeps its energy until it next hits something.
#[test]
fn settled_kinetic_energy_keeps_decaying() {
    let plan = column_plan(300, 20.0, 0.6, 3);
    let scale =
        plan.grains.count as f64 * plan.grains.mass_ave() * plan.gravity * plan.grains.radius_mean;
    let s = settled(plan, 1e-6, 3.0);
    for_each_backend(|kind| {
        let mut b = make_backend(kind, s.model, &s.state, 0).unwrap();
        let mut last = caged_kinetic_energy(b.as_mut());
        while last.0 >= 1e-10 * scale && b.step() < 3_000_000 {
            b.advance(50_000).unwrap();
            last = caged_kinetic_energy(b.as_mut());
        }
        let (ke, rattlers) = last;
        eprintln!(
            "{kind}: caged KE {ke:.3e} erg after {} steps, {rattlers} rattlers",
            b.step()
        );
        assert!(
            ke < 1e-10 * scale,
            "{kind}: caged KE = {ke} erg after {} steps",
            b.step()
        );
        assert!(
            rattlers * 20 < s.state.grains.len(),
            "{kind}: {rattlers} rattlers"
        );
    });
}

/// Σ over contacts of F⊗b as (xx, xz, zx, zz), wall contacts weighted by `wall_weight`.
fn dyad_sum(contacts: &[ContactRecord], wall_weight: f64) -> [f64; 4] {
    let mut s = [0.0; 4];
    for c in contacts {
        let w = if matches!(c.partner, Partner::Wall(_)) {
            wall_weight
        } else {
            1.0
        };
        s[0] += w * c.force[0] * c.branch[0];
        s[1] += w * c.force[0] * c.branch[1];
        s[2] += w * c.force[1] * c.branch[0];
        s[3] += w * c.force[1] * c.branch[1];
    }
    s
}

/// Test 7: the stress field redistributes Σ_c F⊗b without loss. Assigned by contact point
/// (eq. 9 literally), Σ_cells σ A = Σ_c F⊗b; split along branches, a wall contact's mirror
/// half lies outside the silo, so Σ_cells σ A = Σ_pairs F⊗b + ½ Σ_walls F⊗b. Both to
/// round-off (1e−9 relative). And the vertical stress of the bottom row of cells matches the
/// base force per width within 5 % (its cells average σ_zz over the lowest L/20 of the column,
/// where the load differs from the base load by half a row's weight, ~1.5 %).
#[test]
fn stress_field_conserves_the_contact_dyads_and_matches_the_base() {
    let s = frictional_2000();
    for_each_backend(|kind| {
        let mut b = make_backend(kind, s.model, &s.state, 0).unwrap();
        b.advance(10).unwrap();
        for (assignment, wall_weight) in [
            (StressAssignment::ContactPoint, 1.0),
            (StressAssignment::Branch, 0.5),
        ] {
            // Two observations of the same state: the stress field alone (reduced on the GPU
            // by the CUDA backend) and the contact list.
            let req = ObserveRequest {
                stress: Some((20, assignment)),
                wall_contacts: true,
                ..Default::default()
            };
            let o = b.observe(&req).unwrap();
            let field = o.stress.unwrap();
            let listed = b
                .observe(&ObserveRequest {
                    contacts: true,
                    ..Default::default()
                })
                .unwrap();
            let expected = dyad_sum(listed.contacts.as_ref().unwrap(), wall_weight);
            let got = field.integral();
            let scale = expected[0].abs().max(expected[3].abs());
            for k in 0..4 {
                assert!(
                    (got[k] - expected[k]).abs() < 1e-9 * scale,
                    "{kind} {assignment:?} component {k}: {} vs {}",
                    got[k],
                    expected[k]
                );
            }
            if assignment == StressAssignment::Branch {
                let row0: f64 =
                    field.szz[..field.cells_across].iter().sum::<f64>() / field.cells_across as f64;
                let base = o.walls.base_normal / s.plan.silo.width;
                assert!(
                    (row0 / base - 1.0).abs() < 0.05,
                    "{kind}: bottom-row σzz {row0} vs base {base} dyn/cm"
                );
                // Horizontal balance: ∫ σ_xx dz over a vertical line x is the horizontal force
                // T(x) carried across it, and the grains left of the line are in equilibrium:
                // T(x) = F_left + B(x), B(x) the base's x-forces on the grains with centre < x
                // (inertia is negligible here). A column of cells averages T over its width:
                // (1/h)∬σ_xx dA = F_left + Σ_k F_k · (part of the column right of x_k). To 0.2 %
                // in every column, including the two at the walls.
                let (nc, h) = (field.cells_across, field.cell);
                let base: Vec<(f64, f64)> = o
                    .wall_contacts
                    .as_ref()
                    .unwrap()
                    .iter()
                    .filter(|c| c.wall == 2)
                    .map(|c| (c.position, c.tangential))
                    .collect();
                let mut worst = 0.0f64;
                for i in 0..nc {
                    let carried: f64 = (0..field.rows).map(|j| field.sxx[j * nc + i] * h).sum();
                    let right = (i + 1) as f64 * h;
                    let expected = o.walls.left_normal
                        + base
                            .iter()
                            .map(|&(x, f)| f * ((right - x) / h).clamp(0.0, 1.0))
                            .sum::<f64>();
                    worst = worst.max((carried / expected - 1.0).abs());
                    assert!(
                        (carried - expected).abs() < 2e-3 * expected,
                        "{kind}: column {i} carries {carried} dyn across, balance wants {expected} dyn"
                    );
                }
                eprintln!("{kind}: horizontal balance of the stress columns to {worst:.2e}");
            }
        }
    });
}

/// Test 9: a base lowered at v_b follows z_b = z_0 + v_b t exactly (1e−12 cm), and the grains
/// follow it: the grains resting on the base sink with it (mean displacement within 5 % of
/// the base's), the base keeps carrying load, and no grain falls through it.
#[test]
fn lowered_base_is_followed_by_the_grains() {
    let s = frictional_2000();
    for_each_backend(|kind| {
        let mut b = make_backend(kind, s.model, &s.state, 0).unwrap();
        let z0 = b.base().height(b.step(), s.model.dt);
        let t0 = b.time();
        let on_base: Vec<usize> = (0..s.state.grains.len())
            .filter(|&i| s.state.grains.z[i] - s.state.grains.radius[i] < z0 + 1e-3)
            .collect();
        assert!(on_base.len() > 5, "{} grains on the base", on_base.len());
        let v_b = -1.0; // cm/s: a drop of 0.05 cm in 0.05 s
        b.set_base_velocity(v_b).unwrap();
        for _ in 0..15 {
            b.advance(5000).unwrap();
            let o = b.observe(&ObserveRequest::default()).unwrap();
            let expected = z0 + v_b * (b.time() - t0);
            assert!(
                (o.base_z - expected).abs() < 1e-12,
                "{kind}: base at {} cm, expected {expected}",
                o.base_z
            );
            assert!(
                o.walls.base_normal > 0.0,
                "{kind}: the grains lost the base"
            );
        }
        let end = b.download().unwrap();
        let drop = z0 - b.base().height(b.step(), s.model.dt);
        let mean_sink: f64 = on_base
            .iter()
            .map(|&i| s.state.grains.z[i] - end.grains.z[i])
            .sum::<f64>()
            / on_base.len() as f64;
        assert!(
            (mean_sink / drop - 1.0).abs() < 0.05,
            "{kind}: bottom grains sank {mean_sink} cm, base {drop} cm"
        );
        let base_z = z0 - drop;
        for i in 0..end.grains.len() {
            assert!(
                end.grains.z[i] > base_z,
                "{kind}: grain {i} fell through the base"
            );
        }
    });
}
