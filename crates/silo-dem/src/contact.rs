//! The contact law as pure functions (paper eqs. 2–5). The CUDA kernels mirror these one for
//! one; each kernel function names the Rust function it mirrors.
//!
//! Conventions, for a grain α and a partner β (another grain or a wall):
//! - `n` is the unit vector from α's centre towards β, `t = (−n_z, n_x)` the tangent;
//! - rotation is counter-clockwise positive in the x–z plane, so a point at offset `r` from
//!   the centre moves with ω·(−r_z, r_x);
//! - the overlap rate is ξ̇ = (v_α − v_β)·n, the sliding velocity of α's contact point
//!   relative to β's is v_s = (v_α − v_β)·t + (ω_α R_α + ω_β R_β) (ω_β R_β = 0 for a wall);
//! - the force on α is F = −f_n n + f_s t and its torque R_α f_s.
//!
//! Both members of a grain pair evaluate these with negated `n`, `t` and velocity difference,
//! which gives bitwise the same ξ, ξ̇ and v_s: each grain can gather its own contacts and
//! keep its own copy of ζ, and Newton's third law holds exactly.

use crate::params::ContactLaw;
use silo_plan::CapRule;

/// Normal force magnitude, repulsive only: f_n = max(0, k_n ξ + γ_n ξ̇) (eq. 3, sign flipped
/// to a magnitude) [dyn]. `xi` is the overlap ξ > 0 [cm] (eq. 2), `xi_dot` its rate [cm/s].
#[inline(always)]
pub fn normal_force(law: &ContactLaw, xi: f64, xi_dot: f64) -> f64 {
    let f = law.k_n * xi + law.gamma_n * xi_dot;
    if f > 0.0 { f } else { 0.0 }
}

/// Advances the Cundall–Strack spring and returns the tangential force f_s [dyn] along `t`
/// (eqs. 4–5).
///
/// ζ grows with the sliding velocity, ζ̇ = v_s, while |ζ| < μ f_n / k_s (the Heaviside cap of
/// eq. 4). At or above the cap, `law.cap` says what happens ([`CapRule`]):
/// - `Stop` (the default): only changes that shrink |ζ| are integrated (ζ̇ = v_s when
///   ζ·v_s < 0, else ζ̇ = 0), so the spring can unload when sliding reverses;
/// - `Freeze`: nothing is integrated (ζ̇ = 0), eq. 4 read literally;
/// - `Clamp`: ζ̇ = v_s always, and the updated ζ is clamped to |ζ| ≤ μ f_n / k_s.
///
/// Then f_s = −min(|k_s ζ + γ_s ζ̇|, μ f_n)·sgn(ζ) (eq. 5), with ζ the updated value.
#[inline(always)]
pub fn tangential_force(
    law: &ContactLaw,
    mu: f64,
    f_n: f64,
    v_s: f64,
    zeta: &mut f64,
    dt: f64,
) -> f64 {
    let z = *zeta;
    let coulomb = mu * f_n;
    let below_cap = z.abs() * law.k_s < coulomb; // |ζ| < μ f_n / k_s, without a division
    // Most contacts are below the cap, so the rule is consulted only at the cap (the
    // short-circuit keeps the default path as cheap as it was before rules existed).
    let integrate = below_cap
        || (z * v_s < 0.0 && law.cap != CapRule::Freeze) // Stop and Clamp unload
        || law.cap == CapRule::Clamp; // Clamp integrates, then clamps below
    let zeta_dot = if integrate { v_s } else { 0.0 };
    let mut z = z + zeta_dot * dt;
    if law.cap == CapRule::Clamp && z.abs() * law.k_s > coulomb {
        z = (coulomb / law.k_s).copysign(z);
    }
    *zeta = z;
    let spring = (law.k_s * z + law.gamma_s * zeta_dot).abs();
    let mag = if spring < coulomb { spring } else { coulomb };
    // −mag·sgn(ζ), with sgn(0) = 0.
    if z == 0.0 { 0.0 } else { -mag.copysign(z) }
}

/// Result of one contact evaluation: normal magnitude and tangential component [dyn].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactForce {
    /// Normal force magnitude f_n ≥ 0 (pushes α away from β).
    pub f_n: f64,
    /// Tangential force f_s along t = (−n_z, n_x).
    pub f_s: f64,
}

/// Grain–grain contact. `dx, dz` = r_β − r_α [cm]; `dvx, dvz` = v_α − v_β [cm/s];
/// `w_a, w_b` angular velocities [rad/s]; `r_a, r_b` radii [cm]. Returns `None` when the
/// disks do not overlap (ξ ≤ 0), in which case the caller forgets ζ.
/// On contact also returns the unit normal (n_x, n_z).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn grain_contact(
    law: &ContactLaw,
    mu: f64,
    dt: f64,
    dx: f64,
    dz: f64,
    dvx: f64,
    dvz: f64,
    w_a: f64,
    w_b: f64,
    r_a: f64,
    r_b: f64,
    zeta: &mut f64,
) -> Option<(ContactForce, f64, f64)> {
    let d2 = dx * dx + dz * dz;
    let reach = r_a + r_b;
    if d2 >= reach * reach {
        return None;
    }
    let d = d2.sqrt();
    let xi = reach - d; // eq. 2
    if xi <= 0.0 || d == 0.0 {
        return None;
    }
    let inv_d = 1.0 / d;
    let nx = dx * inv_d;
    let nz = dz * inv_d;
    let xi_dot = dvx * nx + dvz * nz;
    // t = (−n_z, n_x); the spin term is grouped so both members add it in the same order.
    let v_s = (dvz * nx - dvx * nz) + (w_a * r_a + w_b * r_b);
    let f_n = normal_force(law, xi, xi_dot);
    let f_s = tangential_force(law, mu, f_n, v_s, zeta, dt);
    Some((ContactForce { f_n, f_s }, nx, nz))
}

/// The three rigid walls of the silo.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wall {
    /// x = 0, outward normal (−1, 0).
    Left = 0,
    /// x = L, outward normal (+1, 0).
    Right = 1,
    /// z = z_b, outward normal (0, −1).
    Base = 2,
}

impl Wall {
    /// All walls, in the fixed order used for force sums and history slots.
    pub const ALL: [Wall; 3] = [Wall::Left, Wall::Right, Wall::Base];
}

/// Grain–wall contact with the same law (the wall is a rigid partner of infinite mass).
/// `gap` is the distance from the grain centre to the wall [cm], `vn` the grain's velocity
/// along the outward normal n minus the wall's, `vt` its velocity along t minus the wall's,
/// `w` its angular velocity, `r` its radius. Returns `None` without overlap.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub fn wall_contact(
    law: &ContactLaw,
    mu_w: f64,
    dt: f64,
    gap: f64,
    vn: f64,
    vt: f64,
    w: f64,
    r: f64,
    zeta: &mut f64,
) -> Option<ContactForce> {
    let xi = r - gap; // eq. 2 with the wall as partner
    if xi <= 0.0 {
        return None;
    }
    let f_n = normal_force(law, xi, vn);
    let f_s = tangential_force(law, mu_w, f_n, vt + w * r, zeta, dt);
    Some(ContactForce { f_n, f_s })
}

/// Force on a grain from a wall contact, as (F_x, F_z) [dyn], for F = −f_n n + f_s t.
#[inline(always)]
pub fn wall_force_vector(wall: Wall, c: ContactForce) -> (f64, f64) {
    match wall {
        // n = (−1, 0), t = (0, −1)
        Wall::Left => (c.f_n, -c.f_s),
        // n = (1, 0), t = (0, 1)
        Wall::Right => (-c.f_n, c.f_s),
        // n = (0, −1), t = (1, 0)
        Wall::Base => (c.f_s, c.f_n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> ContactLaw {
        ContactLaw::from_collision(std::f64::consts::PI, 1e-4, 0.5)
    }

    #[test]
    fn normal_force_is_repulsive_only() {
        let l = law();
        assert_eq!(normal_force(&l, 1e-3, -1e9), 0.0);
        assert!((normal_force(&l, 1e-3, 0.0) - l.k_n * 1e-3).abs() < 1e-6);
    }

    /// Below the cap the spring integrates ζ̇ = v_s; at the cap ζ stops growing and the force
    /// is μ f_n; reversing the slip unloads the spring.
    #[test]
    fn tangential_spring_caps_and_unloads() {
        let l = law();
        let (mu, f_n, dt) = (0.5, 1000.0, 1e-6);
        let mut z = 0.0;
        let f = tangential_force(&l, mu, f_n, 1.0, &mut z, dt);
        assert_eq!(z, 1e-6);
        assert!((f + (l.k_s * 1e-6 + l.gamma_s * 1.0).min(mu * f_n)).abs() < 1e-9);
        let cap = mu * f_n / l.k_s;
        for _ in 0..10_000 {
            tangential_force(&l, mu, f_n, 1.0, &mut z, dt);
        }
        assert!(z >= cap && z < cap + 1.1e-6, "z = {z}, cap = {cap}");
        let f = tangential_force(&l, mu, f_n, 1.0, &mut z, dt);
        assert_eq!(f, -mu * f_n);
        let before = z;
        tangential_force(&l, mu, f_n, -1.0, &mut z, dt);
        assert!(z < before);
    }

    /// The three cap rules on one history: load past the cap, halve f_n, reverse the slip.
    /// Stop keeps the loaded ζ and unloads from it; Freeze keeps ζ even while the slip
    /// reverses; Clamp follows the cap down with f_n and reverses the force after one step.
    #[test]
    fn cap_rules_differ_only_at_the_cap() {
        // The cap μ f_n / k_s = 3.1e-4 cm is ≈ 300 steps of slip at 1 cm/s.
        let (mu, f_n, dt) = (0.5, 1e6, 1e-6);
        let with = |cap| ContactLaw { cap, ..law() };
        let cap_of = |l: &ContactLaw, f_n: f64| mu * f_n / l.k_s;
        for rule in CapRule::ALL {
            let l = with(rule);
            // Below the cap every rule integrates ζ̇ = v_s alike.
            let mut z = 0.0;
            let f = tangential_force(&l, mu, f_n, 1.0, &mut z, dt);
            assert_eq!((z, f), {
                let mut z0 = 0.0;
                (1e-6, tangential_force(&law(), mu, f_n, 1.0, &mut z0, dt))
            });
            for _ in 0..10_000 {
                tangential_force(&l, mu, f_n, 1.0, &mut z, dt);
            }
            let full = cap_of(&l, f_n);
            match rule {
                CapRule::Clamp => assert_eq!(z, full, "clamp holds ζ at the cap"),
                _ => assert!(z >= full && z < full + 1.1e-6, "{rule:?}: z = {z}"),
            }
            // f_n halves: the force is capped at the new μ f_n by every rule.
            let f = tangential_force(&l, mu, 0.5 * f_n, 1.0, &mut z, dt);
            assert_eq!(f, -mu * 0.5 * f_n, "{rule:?}");
            let half = cap_of(&l, 0.5 * f_n);
            match rule {
                CapRule::Clamp => assert_eq!(z, half),
                _ => assert!(z >= full, "{rule:?} keeps the loaded ζ"),
            }
            // The slip reverses for one step.
            let before = z;
            let f = tangential_force(&l, mu, 0.5 * f_n, -1.0, &mut z, dt);
            match rule {
                CapRule::Stop => {
                    assert_eq!(z, before - dt);
                    assert!(f < 0.0, "still loaded the old way: {f}");
                }
                CapRule::Freeze => assert_eq!((z, f), (before, -mu * 0.5 * f_n)),
                CapRule::Clamp => {
                    assert_eq!(z, half - dt);
                    let spring = l.k_s * z - l.gamma_s;
                    assert_eq!(f, -spring.abs().min(mu * 0.5 * f_n));
                }
            }
        }
    }

    /// Evaluating a pair from both sides gives identical scalars and opposite forces.
    #[test]
    fn pair_is_symmetric_bitwise() {
        let l = law();
        let (xa, za, xb, zb) = (0.1234, 5.0, 0.9876, 5.1);
        let (va, vb) = ((0.3, -0.2), (-0.1, 0.05));
        let (wa, wb, ra, rb) = (2.0, -3.0, 0.5, 0.45);
        let (mut z1, mut z2) = (1e-7, 1e-7);
        let (c1, nx1, nz1) = grain_contact(
            &l,
            0.6,
            1e-6,
            xb - xa,
            zb - za,
            va.0 - vb.0,
            va.1 - vb.1,
            wa,
            wb,
            ra,
            rb,
            &mut z1,
        )
        .unwrap();
        let (c2, nx2, nz2) = grain_contact(
            &l,
            0.6,
            1e-6,
            xa - xb,
            za - zb,
            vb.0 - va.0,
            vb.1 - va.1,
            wb,
            wa,
            rb,
            ra,
            &mut z2,
        )
        .unwrap();
        assert_eq!(c1, c2);
        assert_eq!(z1, z2);
        assert_eq!((nx1, nz1), (-nx2, -nz2));
    }
}
