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
    let k = |key: &str| ev.key(key, scope.keys.get(key).map(|d| d.span).unwrap_or_default());
    let at = |key: &str| {
        scope
            .keys
            .get(key)
            .map(|d| d.value.span)
            .unwrap_or_default()
    };
    let range = |key: &str, ok: bool, why: &str| {
        if !ok {
            ev.err(lints::OUT_OF_RANGE, at(key), format!("`{key}` {why}"), None);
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
                    c.value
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
        // Resident: state, neighbour list with its history (SLOTS = 12 a grain) and the
        // observation buffers, ≈ 800 B a grain (measured: RSS of `silo bench` at 1e5 and 4e5 grains); a checkpoint is JSON text, ≈ 1 KB a grain more
        // while it is written. The GPU holds about the same on the card.
        let gib = c.value * 1800.0 / (1u64 << 30) as f64;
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
        let kind = match &st.kind {
            Some((k, s)) => {
                if !STAGE_KINDS.contains(&k.as_str()) {
                    ev.err(
                        lints::UNKNOWN_KIND,
                        *s,
                        format!("unknown stage kind `{k}`"),
                        did_you_mean(k, STAGE_KINDS.iter().copied())
                            .or(Some("kinds: fill, settle, lower, custom".into())),
                    );
                    continue;
                }
                k.clone()
            }
            None if STAGE_KINDS.contains(&st.name.as_str()) => st.name.clone(),
            None => {
                let help = match crate::diag::did_you_mean(&st.name, STAGE_KINDS.iter().copied()) {
                    Some(d) => format!(
                        "{d} (a stage named after its kind is of that kind; otherwise write `stage {} : lower {{ … }}`; kinds: fill, settle, lower, custom)",
                        st.name
                    ),
                    None => format!(
                        "name it after its kind or write `stage {} : lower {{ … }}` (kinds: fill, settle, lower, custom)",
                        st.name
                    ),
                };
                ev.err(
                    lints::UNKNOWN_KIND,
                    st.span,
                    format!("stage `{}` has no kind", st.name),
                    Some(help),
                );
                continue;
            }
        };
        if i > 0 && kind == "fill" {
            ev.err(
                lints::DUPLICATE,
                st.span,
                format!(
                    "a second fill stage `{}`: the grains are placed once, by the first stage",
                    st.name
                ),
                Some("remove it, or make it a settle or custom stage".into()),
            );
        }
        if i == 0 && kind != "fill" {
            ev.err(lints::FIRST_NOT_FILL, st.span, format!("the first stage `{}` is a {kind} stage", st.name), Some("start with `stage fill { lattice = hex; spacing = 1.05 * max_diameter; speed = 1 cm/s }`".into()));
        }
        let mut vals: HashMap<&str, (&ast::Assign, Option<Quantity>)> = HashMap::new();
        for a in &st.assigns {
            if !stage_keys(&kind).contains(&a.key.as_str()) {
                ev.err(
                    lints::UNKNOWN_KEY,
                    a.key_span,
                    format!("a {kind} stage has no key `{}`", a.key),
                    did_you_mean(&a.key, stage_keys(&kind).iter().copied()).or(Some(format!(
                        "{kind} stages take: {}",
                        stage_keys(&kind).join(", ")
                    ))),
                );
                continue;
            }
            if vals.contains_key(a.key.as_str()) {
                ev.err(
                    lints::DUPLICATE,
                    a.key_span,
                    format!("`{}` is set twice", a.key),
                    None,
                );
            }
            let q = if a.key == "lattice" {
                None
            } else {
                ev.expr(&a.value.expr)
            };
            vals.insert(a.key.as_str(), (a, q));
        }
        let get = |key: &str, dim: Dim| -> Option<f64> {
            let (a, q) = vals.get(key)?;
            let q = (*q)?;
            if q.dim != dim {
                ev.err(
                    lints::DIMENSION,
                    a.value.span,
                    format!("`{key}` must be {dim}, not {}", q.dim),
                    unit_hint_found(dim, q.dim),
                );
                return None;
            }
            Some(q.value)
        };
        let stage_kind = match kind.as_str() {
            "fill" => {
                if let Some((a, _)) = vals.get("lattice") {
                    match &a.value.expr {
                        Expr::Path(p, _) if p == "hex" => {}
                        e => ev.err(
                            lints::UNKNOWN_KIND,
                            e.span(),
                            "unknown lattice",
                            Some("the lattice is `hex`".into()),
                        ),
                    }
                }
                let spacing = get("spacing", Dim::LENGTH);
                let factor = match (spacing, max_d) {
                    (Some(s), Some(d)) => s / d,
                    (None, _) => 1.05,
                    _ => 1.05,
                };
                if factor < 1.0 {
                    let sp = vals
                        .get("spacing")
                        .map(|v| v.0.value.span)
                        .unwrap_or(st.span);
                    ev.err(lints::LATTICE_OVERLAPS, sp, format!("the lattice spacing is {factor:.3} maximum diameters: neighbouring grains would overlap"), Some("use a spacing of at least `max_diameter` (the paper: a little more, e.g. 1.05 * max_diameter)".into()));
                }
                let speed = get("speed", Dim::VELOCITY).unwrap_or(1.0);
                if speed < 0.0 {
                    ev.err(
                        lints::OUT_OF_RANGE,
                        vals["speed"].0.value.span,
                        "the initial speed must be ≥ 0",
                        None,
                    );
                }
                plan::StageKind::Fill(plan::Fill {
                    lattice: plan::Lattice::Hex,
                    spacing_factor: factor,
                    speed,
                })
            }
            "settle" => {
                let mut ke = None;
                let mut max_time = get("max_time", Dim::TIME);
                if let Some(c) = &st.until {
                    if c.ops.iter().any(|o| o == "and") {
                        ev.err(
                            lints::UNKNOWN_KIND,
                            c.span,
                            "`and` is not supported in a settle condition",
                            Some("a settle stage ends on `kinetic_energy < E or time > T`".into()),
                        );
                    }
                    let mut seen_q: HashMap<&str, Span> = HashMap::new();
                    if let Some(v) = vals.get("max_time") {
                        seen_q.insert("time", v.0.value.span);
                    }
                    for cmp in &c.comparisons {
                        if let Some(first) = seen_q.insert(cmp.quantity.as_str(), cmp.span) {
                            let (l, _) = sources.line_col(first.file, first.start);
                            ev.err(
                                lints::DUPLICATE,
                                cmp.span,
                                format!(
                                    "a second limit on `{}` in stage `{}` (the first is on line {l})",
                                    cmp.quantity, st.name
                                ),
                                Some("give one limit per quantity: which one should win?".into()),
                            );
                        }
                    }
                    for cmp in &c.comparisons {
                        match (cmp.quantity.as_str(), cmp.op.as_str()) {
                            ("kinetic_energy", "<" | "<=") => {
                                ke = ev.expect(
                                    &cmp.value,
                                    Dim::ENERGY,
                                    "the kinetic-energy threshold",
                                )
                            }
                            ("time", ">" | ">=") => {
                                max_time = ev.expect(&cmp.value, Dim::TIME, "the time limit")
                            }
                            (q, op) => ev.err(
                                lints::UNKNOWN_KIND,
                                cmp.span,
                                format!("cannot end a settle stage on `{q} {op} …`"),
                                Some("use `kinetic_energy < E` and/or `time > T`".into()),
                            ),
                        }
                    }
                }
                if ke.is_none() && max_time.is_none() {
                    ev.err(
                        lints::MISSING_REQUIRED,
                        st.span,
                        format!("settle stage `{}` has no end condition", st.name),
                        Some("add `until kinetic_energy < 1e-12 J or time > 3 s`".into()),
                    );
                }
                if max_time.is_none() && i + 1 < scope.stages.len() {
                    ev.err(
                        lints::NEVER_ENDS,
                        st.span,
                        format!(
                            "stage `{}` has no time limit, so the stages after it may never run",
                            st.name
                        ),
                        Some("add `or time > 3 s` to its `until`".into()),
                    );
                }
                if let Some(t) = max_time.filter(|t| *t <= 0.0) {
                    ev.err(
                        lints::OUT_OF_RANGE,
                        st.span,
                        format!("the time limit {t} s must be > 0"),
                        None,
                    );
                }
                if let Some(extra) = st.check.get(1) {
                    ev.err(
                        lints::DUPLICATE,
                        extra.span(),
                        format!("a second `check every` in stage `{}`", st.name),
                        Some("give the condition one cadence".into()),
                    );
                }
                let check_every = match st.check.first() {
                    Some(e) => cadence(ev, e, dt.map(|d| d.value)),
                    None => Some(plan::Settle::DEFAULT_CHECK_EVERY),
                };
                plan::StageKind::Settle(plan::Settle {
                    kinetic_energy_below: ke,
                    max_time: max_time.unwrap_or(f64::INFINITY),
                    check_every: check_every.unwrap_or(plan::Settle::DEFAULT_CHECK_EVERY),
                })
            }
            "lower" => {
                let v = get("base_velocity", Dim::VELOCITY);
                let duration = get("duration", Dim::TIME);
                let distance = get("distance", Dim::LENGTH);
                if v.is_none() && !vals.contains_key("base_velocity") {
                    ev.err(lints::MISSING_REQUIRED, st.span, format!("lower stage `{}` has no `base_velocity`", st.name), Some("e.g. `base_velocity = -0.001 * sqrt(4 * g * grains.radius.mean)` (the paper's)".into()));
                }
                let duration = match (duration, distance, v) {
                    (Some(t), None, _) => Some(t),
                    (None, Some(d), Some(v)) if v != 0.0 => Some(d.abs() / v.abs()),
                    (None, Some(_), Some(_)) => {
                        ev.err(
                            lints::OUT_OF_RANGE,
                            st.span,
                            "a distance needs a non-zero base velocity",
                            None,
                        );
                        None
                    }
                    (Some(_), Some(_), _) => {
                        ev.err(
                            lints::DUPLICATE,
                            st.span,
                            "give either `duration` or `distance`, not both",
                            None,
                        );
                        None
                    }
                    (None, None, _) => {
                        if !vals.contains_key("duration") && !vals.contains_key("distance") {
                            ev.err(
                                lints::MISSING_REQUIRED,
                                st.span,
                                format!(
                                    "lower stage `{}` has neither `duration` nor `distance`",
                                    st.name
                                ),
                                Some("add e.g. `duration = 4 s`".into()),
                            );
                        }
                        None
                    }
                    _ => None,
                };
                if let Some(t) = duration.filter(|t| *t <= 0.0) {
                    ev.err(
                        lints::OUT_OF_RANGE,
                        st.span,
                        format!("the duration {t} s must be > 0"),
                        None,
                    );
                }
                plan::StageKind::Lower(plan::Lower {
                    base_velocity: v.unwrap_or(0.0),
                    duration: duration.unwrap_or(0.0),
                })
            }
            _ => {
                let duration = get("duration", Dim::TIME);
                if duration.is_none() && !vals.contains_key("duration") {
                    ev.err(
                        lints::MISSING_REQUIRED,
                        st.span,
                        format!("custom stage `{}` has no `duration`", st.name),
                        None,
                    );
                }
                if let Some(t) = duration.filter(|t| !(*t > 0.0 && t.is_finite())) {
                    ev.err(
                        lints::OUT_OF_RANGE,
                        st.span,
                        format!("the duration {t} s must be > 0"),
                        None,
                    );
                }
                plan::StageKind::Custom(plan::Custom {
                    duration: duration.unwrap_or(0.0),
                    base_velocity: get("base_velocity", Dim::VELOCITY).unwrap_or(0.0),
                })
            }
        };
        if kind != "settle"
            && let Some(e) = st.check.first()
        {
            ev.err(
                lints::UNKNOWN_KEY,
                e.span(),
                format!("`check every` belongs to settle stages (it paces their `until`), not {kind} stages"),
                None,
            );
        }
        if kind != "settle"
            && let Some(c) = &st.until
        {
            {
                ev.err(
                    lints::UNKNOWN_KEY,
                    c.span,
                    format!("`until` belongs to settle stages, not {kind} stages"),
                    None,
                );
            }
        }
        for p in &st.probes {
            if let Some((on, span)) = &p.on
                && on != &st.name
            {
                ev.err(
                    lints::PROBE_STAGE,
                    *span,
                    format!(
                        "probe `{}` is written inside stage `{}` but says `on {on}`",
                        p.kind, st.name
                    ),
                    Some(format!(
                        "move it into stage `{on}` or out of every stage; inside a stage, drop `on`"
                    )),
                );
            }
        }
        let probes = st
            .probes
            .iter()
            .filter_map(|p| lower_probe(ev, p, dt.map(|d| d.value)))
            .collect();
        stages.push(plan::Stage {
            name: st.name.clone(),
            kind: stage_kind,
            probes,
        });
    }
    if stages.is_empty() && !library {
        ev.err(
            lints::MISSING_REQUIRED,
            Span::default(),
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
    for (h, in_stage) in all_hooks {
        let point = match h.point.as_str() {
            "on_stage_start" => plan::HookPoint::StageStart,
            "on_stage_end" => plan::HookPoint::StageEnd,
            "on_sample" => plan::HookPoint::Sample,
            other => {
                ev.err(
                    lints::UNKNOWN_KIND,
                    h.span,
                    format!("unknown hook point `{other}`"),
                    did_you_mean(other, HOOK_POINTS.iter().copied()).or(Some(
                        "hook points: on_stage_start, on_stage_end, on_sample".into(),
                    )),
                );
                continue;
            }
        };
        let stage = match (&h.stage, in_stage) {
            (Some((s, span)), _) => {
                if !stage_names.contains(&s.as_str()) {
                    ev.err(
                        lints::PROBE_STAGE,
                        *span,
                        format!("hook in stage `{s}`, which does not exist"),
                        did_you_mean(s, stage_names.iter().copied()),
                    );
                }
                Some(s.clone())
            }
            (None, s) => s,
        };
        let every = h
            .every
            .as_ref()
            .map(|e| cadence(ev, e, dt.map(|d| d.value)))
            .unwrap_or(Some(100))
            .unwrap_or(100);
        let (source, origin) = match &h.code {
            HookCode::Inline(src, span) => {
                let (line, _) = sources.line_col(span.file, span.start);
                compile_rhai(ev, src, *span, sources);
                (
                    src.clone(),
                    format!("{}:{line}", sources.files[span.file].0),
                )
            }
            HookCode::File(path, span) => {
                let from = sources.files[span.file].0.clone();
                match loader.load(path, Some(&from)) {
                    Ok((fname, text)) => {
                        for p in crate::hooks::check(&text) {
                            ev.err(
                                if p.syntax {
                                    lints::RHAI
                                } else {
                                    lints::HOOK_API
                                },
                                *span,
                                format!("{fname}:{}:{}: {}", p.line, p.col, p.message),
                                p.help,
                            );
                        }
                        (text, format!("{fname}:1"))
                    }
                    Err(why) => {
                        ev.err(lints::IMPORT_MISSING, *span, why, None);
                        continue;
                    }
                }
            }
        };
        hooks.push(plan::Hook {
            point,
            stage,
            every,
            source,
            origin,
        });
    }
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
        for v in plan.validate() {
            let span = match v.silo_key.strip_prefix("stage ") {
                Some(stage) => scope
                    .stages
                    .iter()
                    .find(|s| s.name == stage)
                    .map(|s| s.span)
                    .unwrap_or_default(),
                None => at(&v.silo_key),
            };
            ev.err(
                lints::OUT_OF_RANGE,
                span,
                format!("`{}` = {} {}", v.key, v.value, v.rule),
                None,
            );
        }
    }
    Some(plan)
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
    let g = -m_ave * e_n.ln() / t_coll;
    let k = 0.5 * m_ave * (pi * pi / (t_coll * t_coll) + g * g / (m_ave * m_ave));
    let k_n = over[0].unwrap_or(k);
    let k_s = over[1].unwrap_or(k);
    let g_n = over[2].unwrap_or(g);
    let g_s = over[3].unwrap_or(5.0 * g);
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

/// A cadence: a plain number of steps, or a time converted with dt.
pub(super) fn cadence(ev: &Eval, e: &Expr, dt: Option<f64>) -> Option<u64> {
    let q = ev.expr(e)?;
    let steps = if q.dim == Dim::ONE {
        q.value
    } else if q.dim == Dim::TIME {
        (q.value / dt?).round()
    } else {
        ev.err(
            lints::DIMENSION,
            e.span(),
            format!("a cadence is a number of steps or a time, not {}", q.dim),
            Some("write `every 100 steps` or `every 1 ms`".into()),
        );
        return None;
    };
    if !(steps >= 1.0 && steps.fract() == 0.0 && steps < 1e15) {
        ev.err(
            lints::OUT_OF_RANGE,
            e.span(),
            format!("a cadence must be a whole number of steps ≥ 1, not {steps}"),
            None,
        );
        return None;
    }
    Some(steps as u64)
}

pub(super) fn lower_probe(ev: &Eval, p: &ast::Probe, dt: Option<f64>) -> Option<plan::Probe> {
    let every = p
        .every
        .as_ref()
        .map(|e| cadence(ev, e, dt))
        .unwrap_or(Some(100))?;
    let arg_keys: &[&str] = match p.kind.as_str() {
        "wall_profile" => &["bin"],
        "stress_field" => &["cells_across", "assignment"],
        k if PROBES.contains(&k) => &[],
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
                    format!("cells_across must be a whole number in 1..=10000, not {n}"),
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
