//! One stage lowered: its kind, its keys (durations, conditions, cadences), its probes.

use super::*;

/// Lowers stage `i` of the experiment in `scope`; `None` (with a diagnostic) when it cannot
/// be. `max_d` is the largest grain diameter [cm] where known (a fill spacing's unit).
pub(super) fn lower_stage(
    ev: &Eval,
    scope: &Scope,
    sources: &Sources,
    i: usize,
    st: &ast::Stage,
    dt: Option<Quantity>,
    max_d: Option<f64>,
) -> Option<plan::Stage> {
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
                return None;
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
            return None;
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
        if a.value.pm.is_some() {
            ev.err(
                lints::DIMENSION,
                a.value.span,
                format!("`{}` takes a single value, not `a ± b`", a.key),
                Some("only `grains.radius` takes a spread".into()),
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
                            ke = ev.expect(&cmp.value, Dim::ENERGY, "the kinetic-energy threshold")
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
            // Kinetic energy is ≥ 0 and never exactly 0 under gravity: a threshold ≤ 0 is never
            // crossed, and without a time limit the stage (wherever it stands) never ends.
            let never = ke.filter(|e| *e <= 0.0);
            if let (Some(e), None) = (never, max_time) {
                ev.err(
                    lints::NEVER_ENDS,
                    st.until.as_ref().map_or(st.span, |c| c.span),
                    format!(
                        "stage `{}` can never end: `kinetic_energy < {e:.3e} erg` never holds (the \
                         kinetic energy is > 0) and there is no time limit",
                        st.name
                    ),
                    Some("use a positive threshold, e.g. `kinetic_energy < 1e-12 J`, and add `or time > 3 s`".into()),
                );
            } else if max_time.is_none() && i + 1 < scope.stages.len() {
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
            if let Some(v) = v.filter(|v| *v > 0.0) {
                ev.err(
                    lints::OUT_OF_RANGE,
                    st.span,
                    format!(
                        "lower stage `{}` moves the base up (base_velocity = +{} cm/s), into the column",
                        st.name,
                        crate::diag::num(v)
                    ),
                    Some("lowering needs a negative velocity, e.g. `base_velocity = -0.001 * sqrt(4 * g * grains.radius.mean)`; a base pushed up belongs in a `custom` stage".into()),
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
            format!(
                "`check every` belongs to settle stages (it paces their `until`), not {kind} stages"
            ),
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
    Some(plan::Stage {
        name: st.name.clone(),
        kind: stage_kind,
        probes,
    })
}
