//! Model constants derived from the plan: the contact law (paper eqs. 6–7) and the rest of
//! what the stepping kernels need.

use crate::error::{DemError, Result};
use silo_plan::{CapRule, Plan};

/// Spring–dashpot constants of the contact law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactLaw {
    /// Normal stiffness k_n [g/s²] (eq. 7).
    pub k_n: f64,
    /// Tangential stiffness k_s [g/s²] (eq. 7: k_s = k_n).
    pub k_s: f64,
    /// Normal damping γ_n [g/s] (eq. 6).
    pub gamma_n: f64,
    /// Tangential damping γ_s [g/s] (eq. 6: γ_s = 5γ_n).
    pub gamma_s: f64,
    /// How the tangential spring meets the Coulomb cap (eq. 4; [`CapRule`]).
    pub cap: CapRule,
}

impl ContactLaw {
    /// Constants from collision time and restitution, with m_ave = ρπR_ave² (eqs. 6–7):
    /// γ_n = −m_ave ln(e_n)/t_coll, γ_s = 5γ_n, k_n = k_s = (m_ave/2)(π²/t_coll² + γ_n²/m_ave²).
    pub fn from_collision(m_ave: f64, t_coll: f64, restitution: f64) -> ContactLaw {
        let c = silo_plan::Contact {
            t_coll,
            restitution,
            k_n: None,
            k_s: None,
            gamma_n: None,
            gamma_s: None,
            cap: CapRule::Stop,
        };
        let [k_n, k_s, gamma_n, gamma_s] = c.law(m_ave); // eqs. 6–7, one home (silo-plan)
        ContactLaw {
            k_n,
            k_s,
            gamma_n,
            gamma_s,
            cap: CapRule::Stop,
        }
    }
}

/// Everything the stepping kernels need besides the grain state. Plain `Copy` data so that
/// a GPU backend can upload it as one struct.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// Contact law constants.
    pub law: ContactLaw,
    /// Grain–grain friction μ [-].
    pub mu: f64,
    /// Grain–wall friction μ_w [-].
    pub mu_w: f64,
    /// Silo width L [cm]; walls at x = 0 and x = L.
    pub width: f64,
    /// Gravity g [cm/s²], acting along −z.
    pub gravity: f64,
    /// Time step dt [s].
    pub dt: f64,
    /// Verlet skin [cm].
    pub skin: f64,
    /// Largest grain radius [cm] (sizes the neighbour grid).
    pub radius_max: f64,
}

impl Model {
    /// Derives and validates the model constants of a plan.
    pub fn from_plan(plan: &Plan) -> Result<Model> {
        // The one definition of a valid plan (silo_plan::Plan::validate), which `silo check`
        // reports too; the checks below only derive values from it.
        if let Some(v) = plan.validate().into_iter().next() {
            return Err(invalid(v.key, v.value, &v.rule));
        }
        let g = &plan.grains;
        let c = &plan.contact;
        positive("grains.radius_mean", g.radius_mean)?;
        if !(g.radius_half_width >= 0.0 && g.radius_half_width < g.radius_mean) {
            return Err(invalid(
                "grains.radius_half_width",
                g.radius_half_width,
                "must satisfy 0 ≤ ΔR < R_ave",
            ));
        }
        positive("grains.density", g.density)?;
        non_negative("grains.friction", g.friction)?;
        non_negative("silo.wall_friction", plan.silo.wall_friction)?;
        positive("silo.width", plan.silo.width)?;
        positive("contact.t_coll", c.t_coll)?;
        if !(c.restitution > 0.0 && c.restitution <= 1.0) {
            return Err(invalid(
                "contact.restitution",
                c.restitution,
                "must lie in (0, 1]",
            ));
        }
        positive("integrator.dt", plan.integrator.dt)?;
        non_negative("gravity", plan.gravity)?;
        non_negative("neighbor.skin_factor", plan.neighbor.skin_factor)?;
        let mut law = ContactLaw::from_collision(g.mass_ave(), c.t_coll, c.restitution);
        law.cap = c.cap;
        if let Some(v) = c.k_n {
            law.k_n = positive("contact.k_n", v)?;
        }
        if let Some(v) = c.k_s {
            law.k_s = positive("contact.k_s", v)?;
        }
        if let Some(v) = c.gamma_n {
            law.gamma_n = non_negative("contact.gamma_n", v)?;
        }
        if let Some(v) = c.gamma_s {
            law.gamma_s = non_negative("contact.gamma_s", v)?;
        }
        if plan.silo.width < 2.0 * g.radius_max() {
            return Err(invalid(
                "silo.width",
                plan.silo.width,
                &format!(
                    "narrower than one maximum grain diameter ({} cm)",
                    g.max_diameter()
                ),
            ));
        }
        Ok(Model {
            law,
            mu: g.friction,
            mu_w: plan.silo.wall_friction,
            width: plan.silo.width,
            gravity: plan.gravity,
            dt: plan.integrator.dt,
            skin: (plan.neighbor.skin_factor * g.radius_mean).max(1e-9 * g.radius_mean),
            radius_max: g.radius_max(),
        })
    }
}

fn invalid(name: &'static str, value: f64, reason: &str) -> DemError {
    DemError::InvalidParameter {
        name,
        value,
        reason: reason.to_string(),
    }
}

fn positive(name: &'static str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(invalid(name, v, "must be a finite number > 0"))
    }
}

fn non_negative(name: &'static str, v: f64) -> Result<f64> {
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(invalid(name, v, "must be a finite number ≥ 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper quotes γ_n = 2.1776e4 g/s, γ_s = 1.0888e5 g/s, k_n = k_s = 1.6258e9 g/s²
    /// for ρ = 4 g/cm², R_ave = 0.5 cm, t_coll = 1e−4 s, e_n = 0.5 (DESIGN.md §1).
    #[test]
    fn paper_constants() {
        let m = Model::from_plan(&Plan::paper(10, 1)).unwrap();
        let rel = |a: f64, b: f64| ((a - b) / b).abs();
        assert!(rel(m.law.gamma_n, 2.1776e4) < 1e-4, "{}", m.law.gamma_n);
        assert!(rel(m.law.gamma_s, 1.0888e5) < 1e-4);
        assert!(rel(m.law.k_n, 1.6258e9) < 1e-4, "{}", m.law.k_n);
        assert_eq!(m.law.k_n, m.law.k_s);
    }

    #[test]
    fn rejects_unphysical_values() {
        let mut p = Plan::paper(10, 1);
        p.contact.restitution = 0.0;
        assert!(matches!(
            Model::from_plan(&p),
            Err(DemError::InvalidParameter {
                name: "contact.restitution",
                ..
            })
        ));
        let mut p = Plan::paper(10, 1);
        p.grains.radius_half_width = 0.5;
        assert!(Model::from_plan(&p).is_err());
        let mut p = Plan::paper(10, 1);
        p.silo.width = 1.0;
        assert!(Model::from_plan(&p).is_err());
        let mut p = Plan::paper(10, 1);
        p.integrator.dt = f64::NAN;
        assert!(Model::from_plan(&p).is_err());
    }
}
