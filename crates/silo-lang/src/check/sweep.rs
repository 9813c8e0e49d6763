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
        exp_span: span,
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
            // `[0,2, 0,4]`: decimal commas read as four values.
            let text = &sources.files[ax.span.file].1[ax.span.start.min(ax.span.end)..ax.span.end];
            if matches!(ax.values, AxisValues::List(_))
                && let Some(i) = decimal_comma(text)
            {
                let at = ax.span.start + i;
                diags.push(lints::diag(
                    lints::DECIMAL_COMMA,
                    Span::new(ax.span.file, at, at + 1),
                    format!(
                        "`{}` lists {} values; `{}` reads as two numbers, not a decimal comma",
                        ax.key,
                        values.len(),
                        decimal_pair(text, i)
                    ),
                    Some(format!(
                        "write decimals with a point and separate values with `, `: `{}`",
                        decimal_pair(text, i).replace(',', ".")
                    )),
                ));
                continue;
            }
            // The same value twice, also after unit conversion (`2 mm` and `0.2 cm`).
            if let Some((a, b)) = (0..values.len())
                .flat_map(|i| (i + 1..values.len()).map(move |j| (i, j)))
                .find(|&(i, j)| {
                    let (x, y) = (values[i].value, values[j].value);
                    (x - y).abs() <= 1e-12 * x.abs().max(y.abs())
                })
            {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    ax.span,
                    format!(
                        "`{}` has the value {} twice (values {} and {}{}): the same point would run twice",
                        ax.key,
                        crate::diag::num(values[a].value),
                        a + 1,
                        b + 1,
                        if values[a].dim == Dim::ONE { String::new() } else { format!(", in {}", values[a].dim.cgs_unit()) }
                    ),
                    Some("remove the repeated value".into()),
                ));
                continue;
            }
            // A range whose step does not land on its written end.
            if let AxisValues::Range(_, b, Some(_)) = &ax.values
                && let (Some(last), Some(end)) = (values.last(), base.expr(b))
                && (last.value - end.value).abs() > 1e-9 * end.value.abs().max(1e-300)
            {
                diags.push(lints::diag(
                    lints::RANGE_END,
                    ax.span,
                    format!(
                        "the range of `{}` stops at {}: its end {} is not a whole number of steps from its start",
                        ax.key,
                        crate::diag::num(last.value),
                        crate::diag::num(end.value)
                    ),
                    Some("change the step or the end so that the end is reached, or write the values as a list".into()),
                ));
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
    let mut lets = Vec::new();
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
            exp_span: span,
        };
        let p = lower_point(name, &ev, scope, library, loader, sources, point).map(|mut p| {
            p.point_meta = point_meta.clone();
            p
        });
        diags.extend(ev.diags.take());
        if plans.is_empty() && p.is_some() {
            // The `let` values of the first point, for editors (hover): evaluated apart, so
            // that neither the diagnostics nor the unused-name lint change.
            let quiet = RefCell::new(HashSet::new());
            let probe = Eval {
                scope,
                overrides: ev.overrides.clone(),
                memo: Default::default(),
                visiting: Default::default(),
                diags: Default::default(),
                used: &quiet,
                exp_span: span,
            };
            for (let_name, let_span, _) in &scope.let_order {
                if let Some(q) = probe.name(let_name, *let_span) {
                    lets.push((let_name.clone(), q.value, q.dim.cgs_unit()));
                }
            }
        }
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
    // Axes that change nothing: the seed where nothing is random, any axis whose values give
    // identical plans (a `let` that nothing the engine sees depends on).
    if !library && plans.len() == total.max(1) && plans.len() > 1 {
        let mut stride = 1usize;
        let strides: Vec<usize> = axes
            .iter()
            .rev()
            .map(|(_, v)| {
                let s = stride;
                stride *= v.len();
                s
            })
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        let strip = |p: &plan::Plan| {
            let mut q = p.clone();
            q.point.clear();
            q.point_meta.clear();
            q
        };
        for (k, (key, values)) in axes.iter().enumerate() {
            if values.len() < 2 || strides[k] >= plans.len() {
                continue;
            }
            let same = strip(&plans[0]) == strip(&plans[strides[k]]);
            let ax_span = scope
                .sweep
                .as_ref()
                .and_then(|s| {
                    s.axes.iter().find(|a| {
                        let c = canonical(&a.key);
                        c == *key || (c == "grains.radius" && key == "grains.radius.mean")
                    })
                })
                .map(|a| a.span)
                .unwrap_or(span);
            if key == "seed" {
                let random = plans.iter().any(|p| {
                    p.grains.radius_half_width > 0.0
                        || p.stages
                            .iter()
                            .any(|s| matches!(&s.kind, plan::StageKind::Fill(f) if f.speed > 0.0))
                });
                if !random {
                    diags.push(lints::diag(
                        lints::AXIS_NO_EFFECT,
                        ax_span,
                        "the seed draws the radii and the fill's velocity directions, but here the \
                         radii are all equal (ΔR = 0) and the fill speed is 0: every seed runs the \
                         same experiment",
                        Some("drop the seed axis, or give the radius a spread (`radius = 0.5 cm ± 0.1 cm`) or the fill a speed".into()),
                    ));
                }
                continue;
            }
            // `grains.count = round(4000 * (0.5 cm / r)^2)` with `let r`: sweeping the radius
            // leaves the count where `r` put it (the mass per height is not kept).
            if key == "grains.radius.mean"
                && let Some(d) = scope.keys.get("grains.count")
                && uses_length_let(&d.value.expr, scope, &base)
            {
                diags.push(lints::diag(
                    lints::AXIS_NO_EFFECT,
                    ax_span,
                    "the sweep over `grains.radius` does not reach `grains.count`, which is \
                     computed from a `let` length: every point keeps the count of the `let`'s value",
                    Some("sweep the `let` instead (`sweep { r = [0.5 cm, 0.25 cm] }` with `radius = r ± 0.2 * r`)".into()),
                ));
                continue;
            }
            if same {
                let hint = "nothing the engine reads depends on it; sweep the key itself, or use the value where it matters".to_string();
                diags.push(lints::diag(
                    lints::AXIS_NO_EFFECT,
                    ax_span,
                    format!(
                        "the axis `{key}` changes nothing in the plan: its points are the same experiment"
                    ),
                    Some(hint),
                ));
            }
        }
    }
    // A key set as a scalar in this file and swept: the scalar is never used.
    if let Some(sw) = &scope.sweep {
        for ax in &sw.axes {
            let key = canonical(&ax.key);
            // (A swept `let` must be declared with a default; a key need not be set.)
            if let Some(d) = scope.keys.get(&key)
                && d.span.file == ax.span.file
            {
                let (line, _) = sources.line_col(ax.span.file, ax.span.start);
                diags.push(lints::diag(
                    lints::SET_AND_SWEPT,
                    d.span,
                    format!(
                        "`{}` is set here and swept on line {line}: this value is never used",
                        ax.key
                    ),
                    Some("remove the assignment, or the axis".into()),
                ));
            }
        }
    }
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
    let mut keys: Vec<(String, Span)> = scope
        .keys
        .iter()
        .map(|(k, d)| (k.clone(), d.span))
        .collect();
    keys.sort_by(|a, b| a.0.cmp(&b.0));
    Some(Lowered {
        name: name.to_string(),
        plans,
        lets,
        keys,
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

/// The offset in `text` (a list axis as written) of a comma that reads as a decimal comma,
/// outside comments: a comma between two digits with no space in a list that also separates
/// values with `, ` (`[0,2, 0,4]`), or one followed by a leading zero (`[1,05]`). A list written
/// tight throughout (`[1,2,3]`, `[4500,9000]`) is a list.
fn decimal_comma(text: &str) -> Option<usize> {
    let open = text.find('[')?;
    let b = text.as_bytes();
    let mut i = open;
    let (mut tight, mut spaced) = (None, false);
    while i < b.len() {
        match b[i] {
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b'#' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
            }
            b',' if i > 0
                && b[i - 1].is_ascii_digit()
                && b.get(i + 1).is_some_and(|c| c.is_ascii_digit()) =>
            {
                let leading_zero =
                    b[i + 1] == b'0' && b.get(i + 2).is_some_and(|c| c.is_ascii_digit());
                if leading_zero {
                    return Some(i);
                }
                tight = tight.or(Some(i));
            }
            b',' if b.get(i + 1).is_some_and(|c| c.is_ascii_whitespace()) => spaced = true,
            _ => {}
        }
        i += 1;
    }
    tight.filter(|_| spaced)
}

/// The number pair around the comma at `i` (`0,2`).
fn decimal_pair(text: &str, i: usize) -> String {
    let b = text.as_bytes();
    let mut s = i;
    while s > 0 && (b[s - 1].is_ascii_digit() || b[s - 1] == b'.') {
        s -= 1;
    }
    let mut e = i + 1;
    while e < b.len() && (b[e].is_ascii_digit() || b[e] == b'.') {
        e += 1;
    }
    text[s..e].to_string()
}

/// Whether `e` names a `let` whose value is a length.
fn uses_length_let(e: &Expr, scope: &Scope, ev: &Eval) -> bool {
    match e {
        Expr::Path(p, _) => scope.lets.get(p).is_some_and(|d| {
            ev.expr(&d.value.expr).is_some_and(|q| q.dim == Dim::LENGTH)
                || uses_length_let(&d.value.expr, scope, ev)
        }),
        Expr::Binary(_, a, b, _) => uses_length_let(a, scope, ev) || uses_length_let(b, scope, ev),
        Expr::Neg(a, _) => uses_length_let(a, scope, ev),
        Expr::Call(_, args, _) => args.iter().any(|a| uses_length_let(a, scope, ev)),
        _ => false,
    }
}
