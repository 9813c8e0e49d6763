//! Binary collisions and a sliding disk: closed forms of the repulsive-only spring–dashpot law
//! and of Coulomb sliding.

use silo_dem::{Backend, Model, Snapshot};
use silo_plan::Plan;
use silo_tests::{disks, for_each_backend, make_backend};

/// Closed form of the repulsive-only law for effective mass `m_eff`: the overlap obeys
/// m_eff ξ̈ = −k_n ξ − γ_n ξ̇ while the force is positive, i.e. ξ = (v0/ω) e^{−βt} sin ωt with
/// β = γ_n/(2 m_eff), ω² = k_n/m_eff − β². The force k_n ξ + γ_n ξ̇ vanishes first at
/// ωt* = atan2(2βω, −(ω² − β²)); after that the grains separate at constant speed
/// −ξ̇(t*), so e = −ξ̇(t*)/v0 and the overlap lasts t* + ξ(t*)/(e v0).
/// Returns (restitution, overlap duration).
fn closed_form(k_n: f64, gamma_n: f64, m_eff: f64) -> (f64, f64) {
    let beta = gamma_n / (2.0 * m_eff);
    let omega = (k_n / m_eff - beta * beta).sqrt();
    let wt = (2.0 * beta * omega).atan2(-(omega * omega - beta * beta));
    let t_star = wt / omega;
    let decay = (-beta * t_star).exp();
    let xi_dot = decay * (wt.cos() - beta / omega * wt.sin()); // per unit v0
    let xi = decay * wt.sin() / omega; // per unit v0
    let e = -xi_dot;
    (e, t_star + xi / e)
}

fn paper_model(gravity: f64, mu: f64) -> (Plan, Model) {
    let mut plan = Plan::paper(2, 1);
    plan.gravity = gravity;
    plan.grains.radius_half_width = 0.0;
    plan.grains.friction = mu;
    plan.silo.wall_friction = mu;
    let model = Model::from_plan(&plan).unwrap();
    (plan, model)
}

/// Times at which a gap that changes linearly between steps crosses zero, interpolated
/// (exact before and after contact, where the motion is free). Returns (first touch, release).
fn overlap_interval(
    b: &mut dyn Backend,
    gap: impl Fn(&Snapshot) -> f64,
    max_steps: u64,
) -> (f64, f64, Snapshot) {
    let mut prev = b.download().unwrap();
    let mut touch = None;
    for _ in 0..max_steps {
        b.advance(1).unwrap();
        let now = b.download().unwrap();
        let (g0, g1) = (gap(&prev), gap(&now));
        let cross = prev.time + (now.time - prev.time) * g0 / (g0 - g1);
        if g0 > 0.0 && g1 <= 0.0 {
            touch = Some(cross);
        } else if g0 <= 0.0 && g1 > 0.0 {
            return (touch.expect("released before touching"), cross, now);
        }
        prev = now;
    }
    panic!("the contact did not end within {max_steps} steps");
}

/// Test 1: head-on collision of two equal disks (m_eff = m/2), gravity off. The paper's
/// constants give e ≈ 0.550 and an overlap of ≈ 9.96e−5 s (not the nominal e_n = 0.5 and
/// t_coll, because the force is clamped at zero before the overlap closes). Within 1 %.
#[test]
fn head_on_collision_matches_repulsive_only_closed_form() {
    let (plan, model) = paper_model(0.0, 0.6);
    let (e_exp, t_exp) = closed_form(
        model.law.k_n,
        model.law.gamma_n,
        plan.grains.mass_ave() / 2.0,
    );
    assert!(
        (e_exp - 0.550).abs() < 0.001 && (t_exp - 9.96e-5).abs() < 0.01e-5,
        "{e_exp} {t_exp}"
    );
    for_each_backend(|kind| {
        let v0 = 20.0; // relative approach speed [cm/s]
        let snap = disks(
            &plan,
            &[(9.4, 5.0, v0 / 2.0, 0.0), (10.6, 5.0, -v0 / 2.0, 0.0)],
        );
        let mut b = make_backend(kind, model, &snap, 1).unwrap();
        let (t0, t1, end) = overlap_interval(
            b.as_mut(),
            |s| (s.grains.x[1] - s.grains.x[0]).hypot(s.grains.z[1] - s.grains.z[0]) - 1.0,
            1_000_000,
        );
        let e = (end.grains.vx[1] - end.grains.vx[0]) / v0;
        eprintln!(
            "{kind}: pair e = {e:.5} (closed form {e_exp:.5}), overlap {:.5e} s ({t_exp:.5e})",
            t1 - t0
        );
        assert!(
            (e / e_exp - 1.0).abs() < 0.01,
            "{kind}: e = {e}, expected {e_exp}"
        );
        assert!(
            ((t1 - t0) / t_exp - 1.0).abs() < 0.01,
            "{kind}: duration {} s, expected {t_exp}",
            t1 - t0
        );
        // Head on: no tangential force, no spin, momentum conserved.
        assert_eq!(end.grains.omega, vec![0.0, 0.0]);
        assert!((end.grains.vx[0] + end.grains.vx[1]).abs() < 1e-9 * v0);
    });
}

/// Test 2: a disk thrown at the base (a wall partner: m_eff = m), gravity off:
/// e ≈ 0.646, overlap ≈ 1.395e−4 s, within 1 %.
#[test]
fn disk_on_base_matches_wall_closed_form() {
    let (plan, model) = paper_model(0.0, 0.6);
    let (e_exp, t_exp) = closed_form(model.law.k_n, model.law.gamma_n, plan.grains.mass_ave());
    assert!(
        (e_exp - 0.646).abs() < 0.001 && (t_exp - 1.395e-4).abs() < 0.005e-4,
        "{e_exp} {t_exp}"
    );
    for_each_backend(|kind| {
        let v0 = 20.0;
        let snap = disks(&plan, &[(10.0, 0.7, 0.0, -v0)]);
        let mut b = make_backend(kind, model, &snap, 1).unwrap();
        let (t0, t1, end) = overlap_interval(b.as_mut(), |s| s.grains.z[0] - 0.5, 1_000_000);
        let e = end.grains.vz[0] / v0;
        eprintln!(
            "{kind}: wall e = {e:.5} (closed form {e_exp:.5}), overlap {:.5e} s ({t_exp:.5e})",
            t1 - t0
        );
        assert!(
            (e / e_exp - 1.0).abs() < 0.01,
            "{kind}: e = {e}, expected {e_exp}"
        );
        assert!(
            ((t1 - t0) / t_exp - 1.0).abs() < 0.01,
            "{kind}: duration {} s, expected {t_exp}",
            t1 - t0
        );
    });
}

/// Test 3: a disk launched along the base at v0 without spin slides with friction μ_w m g
/// until its contact point stops slipping. Translation decelerates at
/// μ_w g and spin grows at 2μ_w g/R (I = ½mR²), so the slip v + ωR falls at 3μ_w g: sliding
/// lasts v0/(3 μ_w g) (within 3 %), after which it rolls at v0 − μ_w g·t = (2/3) v0 (1 %).
#[test]
fn sliding_disk_ends_rolling_at_two_thirds() {
    let mu = 0.4;
    let (plan, model) = paper_model(981.0, mu);
    for_each_backend(|kind| {
        let v0 = 30.0;
        let m = plan.grains.mass_ave();
        let sink = m * plan.gravity / model.law.k_n; // static overlap m g / k_n
        let mut snap = disks(&plan, &[(2.0, 0.5 - sink, v0, 0.0)]);
        snap.grains.az[0] = 0.0; // at rest vertically: gravity balanced by the base
        let mut b = make_backend(kind, model, &snap, 1).unwrap();
        let t_slide = v0 / (3.0 * mu * plan.gravity);
        let mut slide_end = None;
        let batch = 10;
        while b.time() < 3.0 * t_slide {
            b.advance(batch).unwrap();
            let s = b.download().unwrap();
            let slip = s.grains.vx[0] + s.grains.omega[0] * s.grains.radius[0];
            if slide_end.is_none() && slip.abs() < 1e-3 * v0 {
                slide_end = Some(b.time());
            }
        }
        let t = slide_end.expect("never stopped sliding");
        eprintln!("{kind}: slid {t:.5e} s (expected {t_slide:.5e})");
        assert!(
            (t / t_slide - 1.0).abs() < 0.03,
            "{kind}: slid for {t} s, expected {t_slide}"
        );
        let s = b.download().unwrap();
        let v = s.grains.vx[0];
        assert!(
            (v / (2.0 * v0 / 3.0) - 1.0).abs() < 0.01,
            "{kind}: rolls at {v}, expected {}",
            2.0 * v0 / 3.0
        );
        // Rolling without slip, and no bouncing off the base.
        assert!((v + s.grains.omega[0] * 0.5).abs() < 1e-3 * v0);
        assert!(s.grains.vz[0].abs() < 1e-3);
    });
}
