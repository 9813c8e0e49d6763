//! Lowering one point: every key evaluated and range-checked, stages, probes and hooks, the
//! time-step lints, and `silo_plan::Plan::validate` reported at its key.

use super::*;

pub(super) fn lower_point(
    name: &str,
    ev: &Eval,
    scope: &Scope,
    library: bool,
    loader: &dyn Loader,
    sources: &mut Sources,
    point: Vec<(String, f64)>,
) -> Option<plan::Plan> {
    let k = |key: &str| ev.key(key, scope.keys.get(key).map_or(ev.exp_span, |d| d.span));
    // A swept key's value comes from its sweep axis: reported there, with the point named,
    // not at the line (perhaps in a library) that set its default.
    let axis = |key: &str| {
        scope.sweep.as_ref().and_then(|sw| {
            sw.axes.iter().find(|a| {
                let c = canonical(&a.key);
                c == key || (key == "grains.radius" && c.starts_with("grains.radius"))
            })
        })
    };
    let at = |key: &str| match axis(key) {
        Some(a) => a.span,
        None => scope.keys.get(key).map_or(ev.exp_span, |d| d.value.span),
    };
    let point_note = |key: &str| match axis(key) {
        Some(a) => {
            let c = canonical(&a.key);
            let c = if c == "grains.radius" {
                "grains.radius.mean".to_string()
            } else {
                c
            };
            ev.overrides
                .get(&c)
                .map(|q| {
                    format!(
                        " (at the sweep point `{} = {}`)",
                        a.key,
                        crate::diag::num(q.value)
                    )
                })
                .unwrap_or_default()
        }
        None => String::new(),
    };
    let range = |key: &str, ok: bool, why: &str| {
        if !ok {
            ev.err(
                lints::OUT_OF_RANGE,
                at(key),
                format!("`{key}` {why}{}", point_note(key)),
                None,
            );
        }
    };
    let width = k("silo.width");
    let count = k("grains.count");
    let (r, dr) = match scope.keys.contains_key("grains.radius")
        || ev.overrides.contains_key("grains.radius.mean")
        || ev.overrides.contains_key("grains.radius")
    {
        true => ev
            .radius(at("grains.radius"))
            .map(|(a, b)| (Some(a.value), Some(b.value)))
            .unwrap_or((None, None)),
        false => (None, None),
    };
    let density = k("grains.density");
    let mu = k("grains.friction");
    let mu_w = k("silo.wall_friction");
    let t_coll = k("contact.t_coll");
    let e_n = k("contact.restitution");
    let dt = k("integrator.dt");
    let gravity = k("gravity");
    let seed = k("seed");
    let skin = k("neighbor.skin_factor");
    let base_h = k("silo.base_height");
    let opt = |key: &str| -> Option<f64> {
        if scope.keys.contains_key(key) {
            k(key).map(|q| q.value)
        } else {
            None
        }
    };
    let cap = cap_rule(ev, scope);
    let (k_n, k_s, g_n, g_s) = (
        opt("contact.k_n"),
        opt("contact.k_s"),
        opt("contact.gamma_n"),
        opt("contact.gamma_s"),
    );
    // Range lints (each only when its value is known).
    if let Some(w) = width {
        range("silo.width", w.value > 0.0, "must be > 0");
    }
    if let Some(c) = count {
        if c.value >= 1.0 && c.value.fract() != 0.0 && c.value <= 1e8 {
            range(
                "grains.count",
                false,
                &format!(
                    "must be a whole number, not {}: write `round(…)`, `floor(…)` or `ceil(…)` \
                     around the expression to say how it is rounded",
                    crate::diag::num(c.value)
                ),
            );
        } else {
            range(
                "grains.count",
                c.value >= 1.0 && c.value.fract() == 0.0 && c.value <= 1e8,
                "must be a whole number in 1..=1e8",
            );
        }
    }
    if let Some(c) = count.filter(|c| c.value <= 1e8 && c.value >= 1.0) {
        // Resident share and a checkpoint's (silo_plan::RESIDENT_BYTES_PER_GRAIN, …).
        let per_grain = plan::RESIDENT_BYTES_PER_GRAIN + plan::CHECKPOINT_BYTES_PER_GRAIN;
        let gib = c.value * per_grain / (1u64 << 30) as f64;
        if gib > 4.0 {
            ev.err(
                lints::LARGE_MEMORY,
                at("grains.count"),
                format!(
                    "`grains.count` = {} needs about {gib:.0} GiB of memory (≈ 800 B a grain, \
                     ≈ 1 KB more while a checkpoint is written) and as much on a GPU",
                    c.value
                ),
                Some("make sure the machine has it, or run fewer grains; `--checkpoint-every 0` saves the checkpoint's share".into()),
            );
        }
    }
    if let Some(r) = r {
        range("grains.radius", r > 0.0, "must have a mean radius > 0");
        if let Some(dr) = dr {
            range(
                "grains.radius",
                dr >= 0.0 && dr < r,
                "must have a half-width ΔR with 0 ≤ ΔR < R_ave",
            );
        }
    }
    if let Some(q) = density {
        range("grains.density", q.value > 0.0, "must be > 0");
    }
    if let Some(q) = mu {
        range("grains.friction", q.value >= 0.0, "must be ≥ 0");
    }
    // μ_w defaults to μ (std/paper2018.silo): the same negative value is one mistake, reported
    // at `grains.friction` only.
    let same_as_mu =
        matches!((mu, mu_w), (Some(a), Some(b)) if a.value.to_bits() == b.value.to_bits());
    if let Some(q) = mu_w.filter(|_| !same_as_mu || mu.is_some_and(|m| m.value >= 0.0)) {
        range("silo.wall_friction", q.value >= 0.0, "must be ≥ 0");
    }
    if let Some(q) = t_coll {
        range("contact.t_coll", q.value > 0.0, "must be > 0");
    }
    if let Some(q) = e_n {
        range(
            "contact.restitution",
            q.value > 0.0 && q.value <= 1.0,
            "must lie in (0, 1]",
        );
    }
    for (key, v) in [("contact.k_n", k_n), ("contact.k_s", k_s)] {
        if let Some(v) = v {
            range(key, v > 0.0, "must be > 0");
        }
    }
    for (key, v) in [("contact.gamma_n", g_n), ("contact.gamma_s", g_s)] {
        if let Some(v) = v {
            range(key, v >= 0.0, "must be ≥ 0");
        }
    }
    if let Some(g) = gravity {
        range(
            "gravity",
            g.value > 0.0 && g.value.is_finite(),
            "must be > 0 (its magnitude: gravity points along −z)",
        );
    }
    if let Some(s) = seed {
        range(
            "seed",
            s.value >= 0.0 && s.value.fract() == 0.0 && s.value < 1.8e19,
            "must be a whole number ≥ 0",
        );
    }
    if let Some(s) = skin {
        range(
            "neighbor.skin_factor",
            s.value > 0.0 && s.value <= 2.0,
            "must lie in (0, 2]",
        );
    }
    if let (Some(dt), Some(tc)) = (dt, t_coll) {
        let span = scope
            .keys
            .get("integrator.dt")
            .map(|d| d.value.span)
            .unwrap_or(at("contact.t_coll"));
        // With the law's constants overridden, t_coll no longer says how fast a contact is:
        // judge dt by the fastest time scale of the lightest pair (see `fastest_contact`).
        let overridden = [k_n, k_s, g_n, g_s].iter().any(Option::is_some);
        let density = k("grains.density").map(|q| q.value);
        let e_n = k("contact.restitution").map(|q| q.value);
        let fast = match (overridden, r, dr, density, e_n) {
            (true, Some(r), Some(dr), Some(rho), Some(e)) => {
                fastest_contact(r, dr, rho, tc.value, e, [k_n, k_s, g_n, g_s])
            }
            _ => None,
        };
        let (t_ref, name) = match fast {
            Some((t, why)) if t < tc.value => (t, why),
            _ => (tc.value, "t_coll".to_string()),
        };
        if dt.value <= 0.0 {
            ev.err(lints::OUT_OF_RANGE, span, "`dt` must be > 0", None);
        } else if dt.value > t_ref / 10.0 {
            ev.err(
                lints::TIMESTEP_ERROR,
                span,
                format!(
                    "dt = {:.3e} s is above {name}/10 = {:.3e} s: contacts cannot be integrated",
                    dt.value,
                    t_ref / 10.0
                ),
                Some(format!(
                    "use dt ≤ {:.3e} s ({name}/150, the paper's ratio)",
                    t_ref / 150.0
                )),
            );
        } else if dt.value > t_ref / 50.0 {
            ev.err(
                lints::TIMESTEP_WARNING,
                span,
                format!(
                    "dt = {:.3e} s resolves {name} with only {:.0} steps",
                    dt.value,
                    t_ref / dt.value
                ),
                Some(format!(
                    "dt ≤ {name}/50 is recommended; the paper uses t_coll/150"
                )),
            );
        }
    }
    let max_d = match (r, dr) {
        (Some(r), Some(dr)) => Some(2.0 * (r + dr)),
        _ => None,
    };
    if let (Some(w), Some(d)) = (width, max_d)
        && w.value > 0.0
        && w.value < 3.0 * d
    {
        {
            ev.err(
                lints::NARROW_SILO,
                at("silo.width"),
                format!(
                    "the silo ({} cm) is narrower than three maximum grain diameters ({} cm)",
                    w.value,
                    3.0 * d
                ),
                Some("widen the silo or use smaller grains".into()),
            );
        }
    }
    // Stages.
    let mut stages = Vec::new();
    let stage_names: Vec<&str> = scope.stages.iter().map(|s| s.name.as_str()).collect();
    for (i, st) in scope.stages.iter().enumerate() {
        if let Some(s) = lower_stage(ev, scope, sources, i, st, dt, max_d) {
            stages.push(s);
        }
    }
    if stages.is_empty() && !library {
        ev.err(
            lints::MISSING_REQUIRED,
            ev.exp_span,
            format!("experiment `{name}` has no stages"),
            Some("add at least `stage fill { … }` (or import \"std/paper2018.silo\")".into()),
        );
    }
    // Experiment-level probes attach to their stage.
    for p in &scope.probes {
        match &p.on {
            None => ev.err(
                lints::PROBE_STAGE,
                p.span,
                format!("probe `{}` outside a stage needs `on STAGE`", p.kind),
                Some(format!("write `probe {} on lower every 100 steps`", p.kind)),
            ),
            Some((s, span)) => match stages.iter_mut().find(|t| &t.name == s) {
                Some(t) => {
                    if let Some(pr) = lower_probe(ev, p, dt.map(|d| d.value)) {
                        t.probes.push(pr);
                    }
                }
                None => ev.err(
                    lints::PROBE_STAGE,
                    *span,
                    format!("probe on stage `{s}`, which does not exist"),
                    did_you_mean(s, stage_names.iter().copied())
                        .or(Some(format!("stages: {}", stage_names.join(", ")))),
                ),
            },
        }
    }
    // Hooks, from the experiment and from stages.
    let mut hooks = Vec::new();
    let all_hooks = scope.hooks.iter().map(|h| (h, None)).chain(
        scope
            .stages
            .iter()
            .flat_map(|s| s.hooks.iter().map(move |h| (h, Some(s.name.clone())))),
    );
    let mut placed = Vec::new();
    for (h, in_stage) in all_hooks {
        if let Some(hook) = lower_hook(ev, h, in_stage.clone(), &stage_names, dt, loader, sources) {
            placed.push(PlacedHook {
                ast: h,
                in_stage,
                lowered: hook.clone(),
            });
            hooks.push(hook);
        }
    }
    check_hooks(ev, &stages, &placed, dt.map(|d| d.value));
    check_probes(
        ev,
        scope,
        sources,
        &stages,
        dt.map(|d| d.value),
        width.map(|w| w.value),
        count.map(|c| c.value),
        r,
    );
    let (
        Some(width),
        Some(count),
        Some(r),
        Some(dr),
        Some(density),
        Some(mu),
        Some(mu_w),
        Some(t_coll),
        Some(e_n),
        Some(dt),
        Some(gravity),
        Some(seed),
        Some(skin),
        Some(base_h),
    ) = (
        width, count, r, dr, density, mu, mu_w, t_coll, e_n, dt, gravity, seed, skin, base_h,
    )
    else {
        return None;
    };
    let plan = plan::Plan {
        name: name.to_string(),
        seed: seed.value.max(0.0) as u64,
        silo: plan::Silo {
            width: width.value,
            wall_friction: mu_w.value,
            base_height: base_h.value,
        },
        grains: plan::Grains {
            count: count.value.max(0.0) as usize,
            radius_mean: r,
            radius_half_width: dr,
            density: density.value,
            friction: mu.value,
        },
        contact: plan::Contact {
            t_coll: t_coll.value,
            restitution: e_n.value,
            k_n,
            k_s,
            gamma_n: g_n,
            gamma_s: g_s,
            cap,
        },
        integrator: plan::Integrator { dt: dt.value },
        neighbor: plan::Neighbor {
            skin_factor: skin.value,
        },
        gravity: gravity.value,
        stages,
        hooks,
        point,
        point_meta: vec![],
    };
    // The one definition of a valid plan (what the engine refuses): reported here at the key
    // it comes from, unless this point already has an error (one mistake, one diagnostic).
    let has_error = ev
        .diags
        .borrow()
        .iter()
        .any(|d| d.severity == crate::diag::Severity::Error);
    if !has_error {
        sanity(ev, scope, &plan, &at);
    }
    if !has_error {
        for v in plan.validate() {
            let span = match v.silo_key.strip_prefix("stage ") {
                Some(stage) => scope
                    .stages
                    .iter()
                    .find(|s| s.name == stage)
                    .map_or(ev.exp_span, |s| s.span),
                None => at(&v.silo_key),
            };
            ev.err(
                lints::OUT_OF_RANGE,
                span,
                format!("`{}` = {} {}", v.key, crate::diag::num(v.value), v.rule),
                None,
            );
        }
    }
    Some(plan)
}

/// `contact.cap`: a rule name (`stop`, the default, `clamp` or `freeze`; silo_plan::CapRule).
fn cap_rule(ev: &Eval, scope: &Scope) -> plan::CapRule {
    let Some(def) = scope.keys.get("contact.cap") else {
        return plan::CapRule::default();
    };
    let names = || {
        plan::CapRule::ALL
            .iter()
            .map(|r| format!("`{}`", r.name()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    match &def.value.expr {
        Expr::Path(p, _) if def.value.pm.is_none() => match plan::CapRule::from_name(p) {
            Some(rule) => rule,
            None => {
                ev.err(
                    lints::UNKNOWN_KIND,
                    def.value.span,
                    format!("unknown cap rule `{p}`"),
                    did_you_mean(p, plan::CapRule::ALL.iter().map(|r| r.name()))
                        .or(Some(format!("the rules are {}", names()))),
                );
                plan::CapRule::default()
            }
        },
        _ => {
            ev.err(
                lints::DIMENSION,
                def.value.span,
                "`contact.cap` takes a rule name, not a value",
                Some(format!(
                    "write e.g. `contact {{ cap = clamp }}`; the rules are {} (docs/model.md)",
                    names()
                )),
            );
            plan::CapRule::default()
        }
    }
}

/// The fastest time scale of a contact between the two lightest grains (radius R − ΔR), with
/// the law as the engine builds it (eqs. 6–7 from t_coll and e_n, then the overrides
/// `[k_n, k_s, γ_n, γ_s]`): the damped half-periods π/√(k/m_red − (γ/2m_red)²) of the normal
/// and tangential springs (m_red = m_min/2 normally; m_min/6 tangentially, the contact point of
/// a disk being three times lighter than its centre). Returns it and a name.
pub(super) fn fastest_contact(
    r: f64,
    dr: f64,
    rho: f64,
    t_coll: f64,
    e_n: f64,
    over: [Option<f64>; 4],
) -> Option<(f64, String)> {
    let pi = std::f64::consts::PI;
    let m_ave = rho * pi * r * r;
    let m_min = rho * pi * (r - dr) * (r - dr);
    if !(m_min > 0.0 && t_coll > 0.0 && e_n > 0.0) {
        return None;
    }
    // Eqs. 6–7 and the overrides, from their one home.
    let [k_n, k_s, g_n, g_s] = silo_plan::Contact {
        t_coll,
        restitution: e_n,
        k_n: over[0],
        k_s: over[1],
        gamma_n: over[2],
        gamma_s: over[3],
        cap: silo_plan::CapRule::default(),
    }
    .law(m_ave);
    let (mn, ms) = (0.5 * m_min, m_min / 6.0);
    // Damped half-periods. An overdamped contact (the paper's tangential one is) has none; its
    // explicit integration is stable while dt·γ/m_red < 2, so it counts as a "contact time" of
    // 20 m_red/γ: the E0302 limit (1/10 of it) is then that stability limit, the W0302 one
    // (1/50) a fifth of it.
    let half = |m: f64, k: f64, g: f64| {
        let w2 = k / m - (g / (2.0 * m)).powi(2);
        if w2 > 0.0 {
            pi / w2.sqrt()
        } else {
            20.0 * m / g
        }
    };
    [
        (
            half(mn, k_n, g_n),
            "the normal contact time of the lightest pair",
        ),
        (
            half(ms, k_s, g_s),
            "the tangential contact time of the lightest pair",
        ),
    ]
    .into_iter()
    .filter(|(t, _)| t.is_finite() && *t > 0.0)
    .min_by(|a, b| a.0.total_cmp(&b.0))
    .map(|(t, why)| (t, format!("{why} ({t:.3e} s)")))
}

/// The steps of a cadence expression — a plain number, or a time converted with dt — not yet
/// range-checked; `Err(dim)` for another dimension; `None` when it cannot be evaluated (the
/// evaluator reported why) or dt is unknown.
pub(super) fn cadence_steps(ev: &Eval, e: &Expr, dt: Option<f64>) -> Option<Result<f64, Dim>> {
    let q = ev.expr(e)?;
    Some(if q.dim == Dim::ONE {
        Ok(q.value)
    } else if q.dim == Dim::TIME {
        Ok((q.value / dt?).round())
    } else {
        Err(q.dim)
    })
}

/// `steps` as a cadence: a whole number ≥ 1 (and below 1e15), or `None`.
pub(super) fn whole_steps(steps: f64) -> Option<u64> {
    (steps >= 1.0 && steps.fract() == 0.0 && steps < 1e15).then_some(steps as u64)
}

/// A cadence: a plain number of steps, or a time converted with dt.
pub(super) fn cadence(ev: &Eval, e: &Expr, dt: Option<f64>) -> Option<u64> {
    let steps = match cadence_steps(ev, e, dt)? {
        Ok(s) => s,
        Err(dim) => {
            ev.err(
                lints::DIMENSION,
                e.span(),
                format!("a cadence is a number of steps or a time, not {dim}"),
                Some("write `every 100 steps` or `every 1 ms`".into()),
            );
            return None;
        }
    };
    let whole = whole_steps(steps);
    if whole.is_none() {
        ev.err(
            lints::OUT_OF_RANGE,
            e.span(),
            format!(
                "a cadence must be a whole number of steps ≥ 1, not {}",
                crate::diag::num(steps)
            ),
            None,
        );
    }
    whole
}

pub(super) fn lower_probe(ev: &Eval, p: &ast::Probe, dt: Option<f64>) -> Option<plan::Probe> {
    let every = p
        .every
        .as_ref()
        .map(|e| cadence(ev, e, dt))
        .unwrap_or(Some(100))?;
    let arg_keys: &[&str] = match p.kind.as_str() {
        k if PROBES.contains(&k) => probe_args(k),
        other => {
            ev.err(
                lints::UNKNOWN_KIND,
                p.span,
                format!("unknown probe `{other}`"),
                did_you_mean(other, PROBES.iter().copied())
                    .or(Some(format!("probes: {}", PROBES.join(", ")))),
            );
            return None;
        }
    };
    for (i, a) in p.args.iter().enumerate() {
        if p.args[..i].iter().any(|b| b.key == a.key) {
            ev.err(
                lints::DUPLICATE,
                a.key_span,
                format!("probe `{}` is given `{}` twice", p.kind, a.key),
                Some("give each argument once".into()),
            );
        }
        if a.value.pm.is_some() {
            ev.err(
                lints::OUT_OF_RANGE,
                a.key_span,
                format!("probe argument `{}` cannot take a spread (±)", a.key),
                None,
            );
        }
        if !arg_keys.contains(&a.key.as_str()) {
            ev.err(
                lints::UNKNOWN_KEY,
                a.key_span,
                format!("probe `{}` has no argument `{}`", p.kind, a.key),
                did_you_mean(&a.key, arg_keys.iter().copied()),
            );
        }
    }
    let arg = |k: &str| p.args.iter().find(|a| a.key == k);
    let kind = match p.kind.as_str() {
        "wall_forces" => plan::ProbeKind::WallForces,
        "wall_profile" => {
            let bin = arg("bin")
                .map(|a| ev.expect(&a.value.expr, Dim::LENGTH, "the bin height"))
                .unwrap_or(Some(1.0))?;
            if bin.is_nan() || bin <= 0.0 {
                ev.err(
                    lints::OUT_OF_RANGE,
                    p.span,
                    "the bin height must be > 0",
                    None,
                );
            } else if bin < 1e-4 {
                // One accumulator per bin hit on each wall: a 2 m column in bins of 1e-5 cm
                // would be 4e7 of them.
                ev.err(
                    lints::OUT_OF_RANGE,
                    p.span,
                    format!(
                        "a wall-profile bin of {bin:e} cm is finer than 1 µm: every bin the \
                         column reaches is kept in memory (a 1 m column in such bins: {:.0e} \
                         per wall)",
                        100.0 / bin
                    ),
                    Some("the paper bins by about a grain diameter, e.g. `bin = 1 cm`".into()),
                );
            }
            plan::ProbeKind::WallProfile { bin }
        }
        "stress_field" => {
            let n = arg("cells_across")
                .map(|a| ev.expect(&a.value.expr, Dim::ONE, "cells_across"))
                .unwrap_or(Some(20.0))?;
            if !(n >= 1.0 && n.fract() == 0.0 && n <= 10_000.0) {
                ev.err(
                    lints::OUT_OF_RANGE,
                    p.span,
                    format!(
                        "cells_across must be a whole number in 1..=10000, not {}",
                        crate::diag::num(n)
                    ),
                    None,
                );
            }
            let assignment = match arg("assignment").map(|a| &a.value.expr) {
                None => plan::StressAssignment::Branch,
                Some(Expr::Path(s, _)) if s == "branch" => plan::StressAssignment::Branch,
                Some(Expr::Path(s, _)) if s == "contact_point" => {
                    plan::StressAssignment::ContactPoint
                }
                Some(e) => {
                    ev.err(
                        lints::UNKNOWN_KIND,
                        e.span(),
                        "unknown stress assignment",
                        Some("use `branch` or `contact_point`".into()),
                    );
                    plan::StressAssignment::Branch
                }
            };
            plan::ProbeKind::StressField {
                cells_across: n as usize,
                assignment,
            }
        }
        "wall_force_distribution" => plan::ProbeKind::WallForceDistribution,
        "psi6" => plan::ProbeKind::Psi6,
        _ => plan::ProbeKind::Snapshot,
    };
    Some(plan::Probe { kind, every })
}

/// Physics sanity of a valid plan: located warnings with the number that triggered them, and
/// the one restitution rule for a law written with γ_n instead of e_n.
fn sanity(ev: &Eval, scope: &Scope, plan: &plan::Plan, at: &dyn Fn(&str) -> Span) {
    use crate::diag::num;
    let g = plan.gravity;
    let r = plan.grains.radius_mean;
    let m = plan.grains.mass_ave();
    let [k_n, _, gamma_n, _] = plan.contact.law(m);
    let law_key = if plan.contact.k_n.is_some() {
        "contact.k_n"
    } else {
        "contact.t_coll"
    };
    // Static overlap under one grain's own weight, δ = m g / k_n (a column presses more).
    let delta = m * g / k_n;
    if delta > 0.01 * r {
        ev.err(
            lints::SOFT_CONTACT,
            at(law_key),
            format!(
                "contacts this soft let a grain's own weight press it {} cm into its support \
                 (m g / k_n, {} % of R_ave = {} cm, with k_n = {} g/s²); under a column the \
                 overlaps are larger still",
                num(delta),
                num(100.0 * delta / r),
                num(r),
                num(k_n)
            ),
            Some(format!(
                "stiffen the contact: a shorter `contact.t_coll` (the paper's is 1e-4 s, an overlap of {} cm here) or a larger `contact.k_n`",
                num(m * g / plan.contact.law_for_t_coll(m, 1e-4))
            )),
        );
    }
    // One restitution rule, e_n ∈ (0, 1], whichever way the law is written: with k_n or γ_n
    // set, the normal contact of two average grains (m_red = m_ave/2) must still rebound.
    if plan.contact.k_n.is_some() || plan.contact.gamma_n.is_some() {
        let m_red = 0.5 * m;
        let w0 = (k_n / m_red).sqrt();
        let beta = gamma_n / (2.0 * m_red);
        if beta >= w0 {
            let key = if plan.contact.gamma_n.is_some() {
                "contact.gamma_n"
            } else {
                "contact.k_n"
            };
            ev.err(
                lints::OUT_OF_RANGE,
                at(key),
                format!(
                    "with k_n = {} g/s² and γ_n = {} g/s the normal contact of two average grains \
                     is overdamped (critical damping 2√(k_n m_red) = {} g/s): it never rebounds, \
                     a restitution of 0, outside the (0, 1] that `contact.restitution` must lie in",
                    num(k_n),
                    num(gamma_n),
                    num(2.0 * (k_n * m_red).sqrt())
                ),
                Some("lower `contact.gamma_n`, or give `contact.restitution` and let eqs. 6–7 derive the law".into()),
            );
        }
    }
    // Quasi-static lowering: the paper's base speed is 10⁻³ √(4 g R_ave).
    let v_ref = (4.0 * g * r).sqrt();
    for st in &plan.stages {
        let v = match &st.kind {
            plan::StageKind::Lower(l) => l.base_velocity,
            plan::StageKind::Custom(c) => c.base_velocity,
            _ => continue,
        };
        if v.abs() > 1e-2 * v_ref && v_ref > 0.0 {
            let span = scope
                .stages
                .iter()
                .find(|s| s.name == st.name)
                .and_then(|s| s.assigns.iter().find(|a| a.key == "base_velocity"))
                .map(|a| a.value.span)
                .unwrap_or_else(|| at("stage"));
            ev.err(
                lints::NOT_QUASI_STATIC,
                span,
                format!(
                    "stage `{}` moves the base at {} cm/s, {} × √(4 g R_ave): far from quasi-static \
                     (the paper lowers at 10⁻³ √(4 g R_ave) = {} cm/s); the column is sheared \
                     dynamically and Janssen's static picture does not apply",
                    st.name,
                    num(v),
                    num(v.abs() / v_ref),
                    num(1e-3 * v_ref)
                ),
                Some("`base_velocity = -0.001 * sqrt(4 * g * grains.radius.mean)` is the paper's".into()),
            );
        }
    }
    if scope.keys.contains_key("gravity") && (g / silo_plan::EARTH_GRAVITY - 1.0).abs() > 0.2 {
        let percent = (g / silo_plan::EARTH_GRAVITY * 100.0 - 1.0).abs() < 0.05;
        ev.err(
            lints::UNUSUAL_GRAVITY,
            at("gravity"),
            format!(
                "gravity = {} cm/s² is {} × Earth's {} cm/s²",
                num(g),
                num(g / silo_plan::EARTH_GRAVITY),
                silo_plan::EARTH_GRAVITY
            ),
            Some(if percent {
                "9.81 is Earth's gravity in m/s²: write `gravity = 9.81 m/s^2` (the unit converts) or `981 cm/s^2`".into()
            } else {
                "give the unit you mean (`gravity = 9.81 m/s^2`); a value this far from Earth's is a deliberate choice".into()
            }),
        );
    }
    for (key, mu) in [
        ("grains.friction", plan.grains.friction),
        ("silo.wall_friction", plan.silo.wall_friction),
    ] {
        if mu > 1.5 && scope.keys.contains_key(key) {
            ev.err(
                lints::UNUSUAL_FRICTION,
                at(key),
                format!(
                    "`{key}` = {} is far outside granular experience (measured coefficients lie in 0 … ~1.2; the paper's in 0.1 … 0.8)",
                    num(mu)
                ),
                Some(if mu >= 5.0 {
                    format!("a coefficient, not a percentage: did you mean {}?", num(mu / 100.0))
                } else {
                    "check the value; a coefficient above 1.5 is a deliberate choice".into()
                }),
            );
        }
    }
}
