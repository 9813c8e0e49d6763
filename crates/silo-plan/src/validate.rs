//! What a valid plan is — one home. The engine (`silo_dem::Model::from_plan`) refuses a plan
//! exactly when [`Plan::validate`] reports something, and `silo check` reports the same
//! violations at the `.silo` key they come from, so a file that checks clean is never refused
//! by the run.

use crate::{Plan, ProbeKind, StageKind};

/// One broken rule: the plan field (`key`, as the engine names it), the `.silo` key a user
/// writes it with (`silo_key`), the offending value and the rule.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Plan field, e.g. `grains.radius_half_width`.
    pub key: &'static str,
    /// The `.silo` key (or `stage NAME`) a diagnostic points at, e.g. `grains.radius`.
    pub silo_key: String,
    /// The value found (CGS).
    pub value: f64,
    /// The rule it breaks, e.g. "must be a finite number > 0".
    pub rule: String,
}

/// Most grains in one silo (indices, memory: see the checker's W0305).
pub const MAX_GRAINS: usize = 100_000_000;

/// Host memory a silo holds while it runs [bytes a grain]: state, neighbour list with its
/// history (12 slots a grain) and the observation buffers (measured: RSS of `silo bench` at 1e5
/// and 4e5 grains). The GPU holds about the same on the card. Used by the checker's W0305 and
/// by `silo run`'s refusal of a point this machine's memory cannot hold.
pub const RESIDENT_BYTES_PER_GRAIN: f64 = 800.0;

/// Extra host memory while a checkpoint is written [bytes a grain] (JSON text).
pub const CHECKPOINT_BYTES_PER_GRAIN: f64 = 1000.0;

impl Plan {
    /// Every rule this plan breaks (empty: the engine accepts it).
    pub fn validate(&self) -> Vec<Violation> {
        let mut v = Vec::new();
        let mut rule = |key: &'static str, silo_key: &str, value: f64, ok: bool, why: &str| {
            if !ok {
                v.push(Violation {
                    key,
                    silo_key: silo_key.to_string(),
                    value,
                    rule: why.to_string(),
                });
            }
        };
        const POS: &str = "must be a finite number > 0";
        const NONNEG: &str = "must be a finite number ≥ 0";
        let pos = |x: f64| x.is_finite() && x > 0.0;
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        let g = &self.grains;
        let c = &self.contact;
        rule(
            "grains.count",
            "grains.count",
            g.count as f64,
            (1..=MAX_GRAINS).contains(&g.count),
            "must be a whole number in 1..=1e8",
        );
        rule(
            "grains.radius_mean",
            "grains.radius",
            g.radius_mean,
            pos(g.radius_mean),
            POS,
        );
        rule(
            "grains.radius_half_width",
            "grains.radius",
            g.radius_half_width,
            g.radius_half_width >= 0.0 && g.radius_half_width < g.radius_mean,
            "must satisfy 0 ≤ ΔR < R_ave",
        );
        rule(
            "grains.density",
            "grains.density",
            g.density,
            pos(g.density),
            POS,
        );
        rule(
            "grains.friction",
            "grains.friction",
            g.friction,
            nonneg(g.friction),
            NONNEG,
        );
        rule(
            "silo.wall_friction",
            "silo.wall_friction",
            self.silo.wall_friction,
            nonneg(self.silo.wall_friction),
            NONNEG,
        );
        rule(
            "silo.width",
            "silo.width",
            self.silo.width,
            pos(self.silo.width),
            POS,
        );
        rule(
            "silo.base_height",
            "silo.base_height",
            self.silo.base_height,
            self.silo.base_height.is_finite(),
            "must be finite",
        );
        rule(
            "contact.t_coll",
            "contact.t_coll",
            c.t_coll,
            pos(c.t_coll),
            POS,
        );
        rule(
            "contact.restitution",
            "contact.restitution",
            c.restitution,
            c.restitution > 0.0 && c.restitution <= 1.0,
            "must lie in (0, 1]",
        );
        for (key, x, positive) in [
            ("contact.k_n", c.k_n, true),
            ("contact.k_s", c.k_s, true),
            ("contact.gamma_n", c.gamma_n, false),
            ("contact.gamma_s", c.gamma_s, false),
        ] {
            if let Some(x) = x {
                let ok = if positive { pos(x) } else { nonneg(x) };
                rule(key, key, x, ok, if positive { POS } else { NONNEG });
            }
        }
        rule(
            "integrator.dt",
            "integrator.dt",
            self.integrator.dt,
            pos(self.integrator.dt),
            POS,
        );
        rule(
            "gravity",
            "gravity",
            self.gravity,
            nonneg(self.gravity),
            NONNEG,
        );
        rule(
            "neighbor.skin_factor",
            "neighbor.skin_factor",
            self.neighbor.skin_factor,
            nonneg(self.neighbor.skin_factor),
            NONNEG,
        );
        if pos(self.silo.width) && pos(g.radius_mean) {
            rule(
                "silo.width",
                "silo.width",
                self.silo.width,
                self.silo.width >= 2.0 * g.radius_max(),
                &format!(
                    "narrower than one maximum grain diameter ({} cm)",
                    g.max_diameter()
                ),
            );
        }
        for s in &self.stages {
            let at = format!("stage {}", s.name);
            match &s.kind {
                StageKind::Fill(f) => {
                    rule("fill.speed", &at, f.speed, nonneg(f.speed), NONNEG);
                    if pos(self.silo.width)
                        && pos(g.radius_mean)
                        && let Err(why) = f.rows(self.silo.width, g.radius_max(), g.count)
                    {
                        rule("fill.spacing_factor", &at, f.spacing_factor, false, &why);
                    }
                }
                StageKind::Settle(x) => {
                    rule(
                        "stage.max_time",
                        &at,
                        x.max_time,
                        x.max_time > 0.0 && !x.max_time.is_nan(),
                        "a settle stage's time limit must be > 0 (or none)",
                    );
                    rule(
                        "stage.check_every",
                        &at,
                        x.check_every as f64,
                        x.check_every >= 1,
                        "must be at least 1 step",
                    );
                }
                StageKind::Lower(_) | StageKind::Custom(_) => {}
            }
            // Stages that move the base for a duration: lower and custom.
            let motion = match &s.kind {
                StageKind::Lower(x) => Some((x.duration, x.base_velocity)),
                StageKind::Custom(x) => Some((x.duration, x.base_velocity)),
                _ => None,
            };
            let limit = match &s.kind {
                StageKind::Settle(x) => Some(x.max_time),
                StageKind::Lower(x) => Some(x.duration),
                StageKind::Custom(x) => Some(x.duration),
                StageKind::Fill(_) => None,
            };
            if let Some(t) = limit
                && pos(t)
                && pos(self.integrator.dt)
            {
                rule(
                    "stage.duration",
                    &at,
                    t,
                    s.max_steps(self.integrator.dt) >= 1,
                    &format!(
                        "is shorter than one time step (dt = {:.3e} s): the stage would take no step",
                        self.integrator.dt
                    ),
                );
            }
            if let Some((duration, velocity)) = motion {
                rule("stage.duration", &at, duration, pos(duration), POS);
                rule(
                    "stage.base_velocity",
                    &at,
                    velocity,
                    velocity.is_finite(),
                    "must be finite",
                );
            }
            for p in &s.probes {
                rule(
                    "probe.every",
                    &at,
                    p.every as f64,
                    p.every >= 1,
                    "a cadence must be ≥ 1 step",
                );
                if let ProbeKind::WallProfile { bin } = p.kind {
                    rule("probe.bin", &at, bin, pos(bin), POS);
                }
            }
        }
        v
    }
}
