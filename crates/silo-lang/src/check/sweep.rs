//! The sweep: axes checked and expanded, one `Plan` per point.

use super::*;

#[allow(clippy::too_many_arguments)]
pub(super) fn lower(
    name: &str,
    span: Span,
    scope: &Scope,
    library: bool,
    loader: &dyn Loader,
    sources: &mut Sources,
    diags: &mut Vec<Diagnostic>,
) -> Option<Lowered> {
    let used = RefCell::new(HashSet::new());
    let base = Eval {
        scope,
        overrides: HashMap::new(),
        memo: Default::default(),
        visiting: Default::default(),
        diags: Default::default(),
        used: &used,
    };
    // Required keys.
    if !library {
        let swept: HashSet<String> = scope
            .sweep
            .iter()
            .flat_map(|s| s.axes.iter().map(|a| canonical(&a.key)))
            .collect();
        for k in KEYS.iter().filter(|k| k.required) {
            if !scope.keys.contains_key(k.key) && !swept.contains(k.key) {
                diags.push(lints::diag(
                    lints::MISSING_REQUIRED,
                    span,
                    format!("experiment `{name}` does not set `{}`", k.key),
                    Some(format!(
                        "add `{}` (e.g. in its block, or import \"std/paper2018.silo\")",
                        k.key
                    )),
                ));
            }
        }
    }
    // Sweep axes.
    let mut axes: Vec<(String, Vec<Quantity>)> = Vec::new();
    if let Some(sw) = &scope.sweep {
        let mut seen = HashSet::new();
        for ax in &sw.axes {
            let key = canonical(&ax.key);
            let key = if key == "grains.radius" {
                "grains.radius.mean".to_string()
            } else {
                key
            };
            if CHOICE_KEYS.contains(&key.as_str()) {
                diags.push(lints::diag(
                    lints::DIMENSION,
                    ax.key_span,
                    format!("`{}` names a rule and cannot be swept", ax.key),
                    Some(format!(
                        "run once per rule into its own folder, e.g. `silo run FILE --set {key}=clamp --out runs/clamp`"
                    )),
                ));
                continue;
            }
            let dim = if let Some(s) = spec(&key) {
                Some(s.dim)
            } else if RADIUS_PARTS.contains(&key.as_str()) {
                Some(Dim::LENGTH)
            } else if scope.lets.contains_key(&key) {
                None
            } else {
                let mut cands: Vec<&str> = KEYS.iter().map(|k| k.key).collect();
                cands.extend(RADIUS_PARTS);
                cands.extend(scope.lets.keys().map(|k| k.as_str()));
                diags.push(lints::diag(
                    lints::UNKNOWN_KEY,
                    ax.key_span,
                    format!("cannot sweep `{}`: no such key or binding", ax.key),
                    did_you_mean(&ax.key, cands),
                ));
                continue;
            };
            if !seen.insert(key.clone()) {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    ax.key_span,
                    format!("`{}` is swept twice", ax.key),
                    None,
                ));
                continue;
            }
            let values: Option<Vec<Quantity>> = match &ax.values {
                AxisValues::List(items) => items.iter().map(|e| base.expr(e)).collect(),
                AxisValues::Range(a, b, step) => {
                    let (a, b) = (base.expr(a), base.expr(b));
                    let st = step.as_ref().map(|s| base.expr(s));
                    match (a, b, st) {
                        (Some(a), Some(b), st) => {
                            let st = match st {
                                None => Some(Quantity::new(1.0, a.dim)),
                                Some(s) => s,
                            };
                            st.and_then(|s| {
                                if a.dim != b.dim || s.dim != a.dim {
                                    base.err(lints::DIMENSION, ax.span, format!("range bounds and step must share a dimension ({}, {}, {})", a.dim, b.dim, s.dim), None);
                                    return None;
                                }
                                if s.value.is_nan() || s.value <= 0.0 || b.value < a.value {
                                    base.err(lints::EMPTY_SWEEP, ax.span, format!("the range of `{}` is empty", ax.key), Some("write `a..=b step s` with a ≤ b and s > 0".into()));
                                    return None;
                                }
                                let n = ((b.value - a.value) / s.value * (1.0 + 1e-12)).floor() as usize + 1;
                                if n > 100_000 {
                                    base.err(lints::OUT_OF_RANGE, ax.span, format!("the range of `{}` has {n} values", ax.key), Some("a sweep axis holds at most 100 000 values".into()));
                                    return None;
                                }
                                Some((0..n).map(|k| Quantity::new(a.value + k as f64 * s.value, a.dim)).collect())
                            })
                        }
                        _ => None,
                    }
                }
            };
            let Some(values) = values else { continue };
            if values.is_empty() {
                diags.push(lints::diag(
                    lints::EMPTY_SWEEP,
                    ax.span,
                    format!("`{}` has no values", ax.key),
                    None,
                ));
                continue;
            }
            if let Some(d) = dim.filter(|d| values.iter().any(|v| v.dim != *d)) {
                diags.push(lints::diag(
                    lints::DIMENSION,
                    ax.span,
                    format!("`{}` must be {d}", ax.key),
                    unit_hint(d),
                ));
                continue;
            }
            axes.push((key, values));
        }
    }
    diags.extend(base.diags.take());
    let total: usize = axes.iter().fold(1usize, |n, a| n.saturating_mul(a.1.len()));
    if total > 1_000_000 {
        diags.push(lints::diag(
            lints::OUT_OF_RANGE,
            scope.sweep.as_ref().map(|s| s.span).unwrap_or(span),
            format!("the sweep has {total} points"),
            Some("split it into several experiments".into()),
        ));
        return None;
    }
    // The column type of each axis, the same for all its points (docs/outputs.md).
    let point_meta: Vec<silo_plan::AxisMeta> = axes
        .iter()
        .map(|(k, v)| silo_plan::AxisMeta {
            unit: v.first().map(|q| q.dim.cgs_unit()).unwrap_or_default(),
            // Counts are integers; a key of the plan that is a real number (a friction of 1)
            // stays a float column whatever its values; a `let` is an integer when all its
            // values are whole numbers.
            integer: (k == "seed" || k == "grains.count" || spec(k).is_none())
                && v.iter().all(|q| {
                    q.dim == Dim::ONE && q.value.fract() == 0.0 && q.value.abs() < 9.007_199e15
                }),
        })
        .collect();
    let mut plans = Vec::new();
    let mut idx = vec![0usize; axes.len()];
    for _ in 0..total.max(1) {
        let overrides: HashMap<String, Quantity> = axes
            .iter()
            .zip(&idx)
            .map(|((k, v), &i)| (k.clone(), v[i]))
            .collect();
        let point: Vec<(String, f64)> = axes
            .iter()
            .zip(&idx)
            .map(|((k, v), &i)| (k.clone(), v[i].value))
            .collect();
        let ev = Eval {
            scope,
            overrides,
            memo: Default::default(),
            visiting: Default::default(),
            diags: Default::default(),
            used: &used,
        };
        let p = lower_point(name, &ev, scope, library, loader, sources, point).map(|mut p| {
            p.point_meta = point_meta.clone();
            p
        });
        diags.extend(ev.diags.take());
        if let Some(p) = p {
            plans.push(p);
        }
        // Odometer: last axis fastest.
        for k in (0..idx.len()).rev() {
            idx[k] += 1;
            if idx[k] < axes[k].1.len() {
                break;
            }
            idx[k] = 0;
        }
    }
    if !library {
        for (let_name, let_span, own) in &scope.let_order {
            if *own && !used.borrow().contains(let_name) {
                diags.push(lints::diag(
                    lints::UNUSED,
                    *let_span,
                    format!("`{let_name}` is never used"),
                    Some("remove it, or prefix its name with `_`".into()),
                ));
            }
        }
    }
    diags.retain(|d| {
        !(d.code == lints::UNUSED.code
            && sources.files[d.span.file].1[d.span.start..d.span.end].starts_with('_'))
    });
    // A campaign of days: said where the sweep (or the experiment) is written.
    let gpu_s = silo_plan::gpu_seconds(&plans);
    if !library && gpu_s > 86_400.0 && plans.len() == total.max(1) {
        let cpu_s: f64 = plans.iter().map(silo_plan::particle_steps).sum::<f64>()
            / (silo_plan::CPU_RATE_PER_THREAD * 8f64.powf(0.8));
        diags.push(lints::diag(
            lints::LONG_RUN,
            scope.sweep.as_ref().map(|s| s.span).unwrap_or(span),
            format!(
                "`{name}` is priced at {} on one GPU and {} on 8 CPU threads ({} point{}, {:.2e} particle-steps at most)",
                days(gpu_s),
                days(cpu_s),
                plans.len(),
                if plans.len() == 1 { "" } else { "s" },
                plans.iter().map(silo_plan::particle_steps).sum::<f64>()
            ),
            Some("`silo plan FILE` gives the price per stage (with this machine's measured rate after `silo bench`); run a slice first (`--set seed=1..=3`), or split the sweep into runs that fit your allocation".into()),
        ));
    }
    Some(Lowered {
        name: name.to_string(),
        plans,
    })
}

fn days(s: f64) -> String {
    if s >= 86_400.0 {
        format!(
            "≈ {} days",
            crate::diag::num((s / 86_400.0 * 10.0).round() / 10.0)
        )
    } else {
        format!(
            "≈ {} h",
            crate::diag::num((s / 3600.0 * 10.0).round() / 10.0)
        )
    }
}
