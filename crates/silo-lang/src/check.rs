//! Checking and lowering: imports, name resolution, unit checking, range lints, the sweep, and
//! the `Plan` of every sweep point. Reports every problem it finds; never panics on any input.

use crate::ast::{self, AxisValues, Expr, HookCode, Member};
use crate::diag::{Diagnostic, Severity, Sources, Span, did_you_mean};
use crate::lints::{self, Lint};
use crate::loader::Loader;
use crate::units::{self, Dim, EvalError, Quantity};
use silo_plan as plan;
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};

/// The result of checking one root file.
#[derive(Debug, Default)]
pub struct Checked {
    /// Every file read (root first, then imports).
    pub sources: Sources,
    /// All problems, in source order per file.
    pub diagnostics: Vec<Diagnostic>,
    /// Experiments with the plans of their sweep points (only when the file has no errors).
    /// A library (a file with no `experiment`) is checked as one experiment named after its
    /// path, with `library` set: it is meant to be imported, not run.
    pub experiments: Vec<Lowered>,
    /// The file has no `experiment` block.
    pub library: bool,
}

impl Checked {
    /// Whether any diagnostic is an error.
    pub fn has_errors(&self) -> bool {
        self.diagnostics
            .iter()
            .any(|d| d.severity == Severity::Error)
    }
}

/// One experiment, lowered.
#[derive(Debug, Clone)]
pub struct Lowered {
    /// Experiment name.
    pub name: String,
    /// One plan per sweep point, in sweep order (the last axis varies fastest).
    pub plans: Vec<plan::Plan>,
}

/// A settable key: canonical name, dimension, whether it must be given.
struct KeySpec {
    key: &'static str,
    dim: Dim,
    required: bool,
}

const KEYS: &[KeySpec] = &[
    KeySpec {
        key: "silo.width",
        dim: Dim::LENGTH,
        required: true,
    },
    KeySpec {
        key: "silo.wall_friction",
        dim: Dim::ONE,
        required: false,
    },
    KeySpec {
        key: "silo.base_height",
        dim: Dim::LENGTH,
        required: false,
    },
    KeySpec {
        key: "grains.count",
        dim: Dim::ONE,
        required: true,
    },
    KeySpec {
        key: "grains.radius",
        dim: Dim::LENGTH,
        required: true,
    },
    KeySpec {
        key: "grains.density",
        dim: Dim::AREAL_DENSITY,
        required: true,
    },
    KeySpec {
        key: "grains.friction",
        dim: Dim::ONE,
        required: true,
    },
    KeySpec {
        key: "contact.t_coll",
        dim: Dim::TIME,
        required: true,
    },
    KeySpec {
        key: "contact.restitution",
        dim: Dim::ONE,
        required: true,
    },
    KeySpec {
        key: "contact.k_n",
        dim: Dim::STIFFNESS,
        required: false,
    },
    KeySpec {
        key: "contact.k_s",
        dim: Dim::STIFFNESS,
        required: false,
    },
    KeySpec {
        key: "contact.gamma_n",
        dim: Dim::DAMPING,
        required: false,
    },
    KeySpec {
        key: "contact.gamma_s",
        dim: Dim::DAMPING,
        required: false,
    },
    KeySpec {
        key: "integrator.dt",
        dim: Dim::TIME,
        required: false,
    },
    KeySpec {
        key: "neighbor.skin_factor",
        dim: Dim::ONE,
        required: false,
    },
    KeySpec {
        key: "gravity",
        dim: Dim::ACCELERATION,
        required: false,
    },
    KeySpec {
        key: "seed",
        dim: Dim::ONE,
        required: false,
    },
];

/// Sweepable parts of `grains.radius`.
const RADIUS_PARTS: &[&str] = &["grains.radius.mean", "grains.radius.half_width"];

fn spec(key: &str) -> Option<&'static KeySpec> {
    KEYS.iter().find(|k| k.key == key)
}

/// Canonical key of a top-level assignment (`dt` → `integrator.dt`).
fn canonical(key: &str) -> String {
    match key {
        "dt" => "integrator.dt".into(),
        "t_coll" => "contact.t_coll".into(),
        k => k.to_string(),
    }
}

/// Longest chain of definitions (`let a = b`, `let b = c`, …) evaluated before giving up: the
/// evaluation recurses along it.
const MAX_DEFINITION_DEPTH: usize = 200;

/// Names an expression may use besides keys and `let`s.
const NAMES: &[&str] = &[
    "pi",
    "g",
    "t_coll",
    "dt",
    "max_diameter",
    "mean_diameter",
    "m_ave",
    "radius.mean",
    "radius.half_width",
    "grains.radius.mean",
    "grains.radius.half_width",
];

#[derive(Clone)]
struct Def {
    value: ast::Value,
    span: Span,
}

/// Everything defined for one experiment, after merging imports, top-level defaults and the
/// experiment's own members (later definitions override earlier ones by key).
#[derive(Default)]
struct Scope {
    keys: HashMap<String, Def>,
    lets: HashMap<String, Def>,
    let_order: Vec<(String, Span, bool)>,
    stages: Vec<ast::Stage>,
    probes: Vec<ast::Probe>,
    hooks: Vec<ast::Hook>,
    sweep: Option<ast::Sweep>,
}

/// Checks the file `root` and everything it imports.
pub fn check(root: &str, loader: &dyn Loader) -> Checked {
    check_with(root, loader, &[])
}

/// Checks the file `root` with command-line overrides (`--set KEY=VALUE`, see
/// [`crate::overrides`]) applied to every experiment after its own members.
pub fn check_with(root: &str, loader: &dyn Loader, overrides: &[String]) -> Checked {
    let mut out = Checked::default();
    let mut diags = Vec::new();
    let text = match loader.load(root, None) {
        Ok((name, text)) => {
            out.sources.add(name, text.clone());
            text
        }
        Err(why) => {
            out.sources.add(root, "");
            out.diagnostics.push(lints::diag(
                lints::IMPORT_MISSING,
                Span::new(0, 0, 0),
                why,
                Some("check the path".into()),
            ));
            return out;
        }
    };
    let root_ast = match crate::parse::parse(&text, 0) {
        Ok(f) => f,
        Err(d) => {
            out.diagnostics.push(d);
            return out;
        }
    };
    // Imports, depth first; each file's defaults in order, imports before the importer.
    let mut defaults: Vec<(Member, bool)> = Vec::new();
    let mut stack = vec![out.sources.files[0].0.clone()];
    let mut loaded = HashSet::new();
    load_imports(
        &root_ast,
        0,
        loader,
        &mut out.sources,
        &mut stack,
        &mut loaded,
        &mut defaults,
        &mut diags,
    );
    defaults.extend(root_ast.defaults.iter().cloned().map(|m| (m, true)));

    let mut names = HashSet::new();
    for e in &root_ast.experiments {
        if !names.insert(e.name.clone()) {
            diags.push(lints::diag(
                lints::DUPLICATE,
                e.span,
                format!("experiment `{}` is defined twice", e.name),
                None,
            ));
        }
    }
    let library = root_ast.experiments.is_empty();
    out.library = library;
    let sets = crate::overrides::parse(overrides, &mut out.sources, &mut diags);
    let experiments: Vec<(String, Vec<Member>, Span)> = if library {
        vec![(out.sources.files[0].0.clone(), vec![], Span::new(0, 0, 0))]
    } else {
        root_ast
            .experiments
            .iter()
            .map(|e| (e.name.clone(), e.members.clone(), e.span))
            .collect()
    };
    for (name, members, span) in experiments {
        let first = diags.len();
        let mut scope = Scope::default();
        let mut own_keys: HashMap<String, Span> = HashMap::new();
        for (m, own) in &defaults {
            add_member(
                &mut scope,
                m,
                false,
                *own && !library,
                &mut own_keys,
                &mut diags,
            );
        }
        own_keys.clear();
        for m in &members {
            add_member(&mut scope, m, true, true, &mut own_keys, &mut diags);
        }
        apply_overrides(&mut scope, &sets, &mut diags);
        if let Some(l) = lower(
            &name,
            span,
            &scope,
            library,
            loader,
            &mut out.sources,
            &mut diags,
        ) {
            out.experiments.push(l);
        }
        // Per experiment: one experiment's mistake never hides another's diagnostic.
        let mut own = diags.split_off(first);
        drop_consequences(&mut own);
        diags.extend(own);
    }
    dedup(&mut diags);
    out.diagnostics = diags;
    if out.has_errors() {
        out.experiments.clear();
    }
    out
}

/// Applies `--set` overrides to an experiment's scope: a key or `let` replaces its value (and
/// a sweep axis over it), a stage setting replaces or adds that setting, an axis replaces or
/// adds that axis.
fn apply_overrides(
    scope: &mut Scope,
    sets: &[crate::overrides::Override],
    diags: &mut Vec<Diagnostic>,
) {
    use crate::overrides::Target;
    for o in sets {
        match &o.what {
            Target::Key(a) => {
                let key = canonical(&a.key);
                let is_let = spec(&key).is_none() && scope.lets.contains_key(&a.key);
                let member = if is_let {
                    Member::Let(a.clone())
                } else {
                    Member::Assign(a.clone())
                };
                add_member(scope, &member, true, false, &mut HashMap::new(), diags);
                if let Some(sw) = &mut scope.sweep {
                    sw.axes.retain(|ax| {
                        let k = canonical(&ax.key);
                        k != key && !(key == "grains.radius" && k.starts_with("grains.radius"))
                    });
                    if sw.axes.is_empty() {
                        scope.sweep = None;
                    }
                }
            }
            Target::Stage(s) => {
                let Some(t) = scope.stages.iter_mut().find(|t| t.name == s.name) else {
                    diags.push(lints::diag(
                        lints::BAD_OVERRIDE,
                        s.span,
                        format!(
                            "`--set {}`: the experiment has no stage `{}`",
                            o.text, s.name
                        ),
                        Some(format!(
                            "its stages are: {}",
                            scope
                                .stages
                                .iter()
                                .map(|t| t.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        )),
                    ));
                    continue;
                };
                for a in &s.assigns {
                    match t.assigns.iter_mut().find(|b| b.key == a.key) {
                        Some(b) => *b = a.clone(),
                        None => t.assigns.push(a.clone()),
                    }
                }
                if s.until.is_some() {
                    t.until = s.until.clone();
                }
                if !s.check.is_empty() {
                    t.check = s.check.clone();
                }
            }
            Target::Axis(ax) => {
                let key = canonical(&ax.key);
                match &mut scope.sweep {
                    Some(sw) => match sw.axes.iter_mut().find(|b| canonical(&b.key) == key) {
                        Some(b) => *b = ax.clone(),
                        None => sw.axes.push(ax.clone()),
                    },
                    None => {
                        scope.sweep = Some(ast::Sweep {
                            span: ax.span,
                            axes: vec![ax.clone()],
                        })
                    }
                }
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn load_imports(
    file: &ast::File,
    _file_index: usize,
    loader: &dyn Loader,
    sources: &mut Sources,
    stack: &mut Vec<String>,
    loaded: &mut HashSet<String>,
    defaults: &mut Vec<(Member, bool)>,
    diags: &mut Vec<Diagnostic>,
) {
    for imp in &file.imports {
        let from = stack.last().cloned();
        match loader.load(&imp.path, from.as_deref()) {
            Err(why) => diags.push(lints::diag(lints::IMPORT_MISSING, imp.span, why, Some("standard-library modules start with `std/`; other paths are relative to the importing file".into()))),
            Ok((name, text)) => {
                if stack.contains(&name) {
                    let chain = stack.iter().chain(std::iter::once(&name)).cloned().collect::<Vec<_>>().join(" → ");
                    diags.push(lints::diag(lints::IMPORT_CYCLE, imp.span, format!("import cycle: {chain}"), Some("remove one of the imports".into())));
                    continue;
                }
                if !loaded.insert(name.clone()) {
                    continue; // already imported elsewhere: its defaults are in place
                }
                let idx = sources.add(name.clone(), text.clone());
                match crate::parse::parse(&text, idx) {
                    Err(d) => diags.push(d),
                    Ok(ast) => {
                        stack.push(name);
                        load_imports(&ast, idx, loader, sources, stack, loaded, defaults, diags);
                        stack.pop();
                        defaults.extend(ast.defaults.into_iter().map(|m| (m, false)));
                    }
                }
            }
        }
    }
}

fn add_member(
    scope: &mut Scope,
    m: &Member,
    in_experiment: bool,
    own: bool,
    seen: &mut HashMap<String, Span>,
    diags: &mut Vec<Diagnostic>,
) {
    let mut set_key =
        |scope: &mut Scope, key: String, a: &ast::Assign, diags: &mut Vec<Diagnostic>| {
            if spec(&key).is_none() {
                let cands = KEYS.iter().map(|k| k.key);
                let short = key.rsplit('.').next().unwrap_or(&key).to_string();
                let help = did_you_mean(&key, cands.clone()).or_else(|| {
                    KEYS.iter()
                        .find(|k| k.key.ends_with(&format!(".{short}")))
                        .map(|k| format!("did you mean `{}`?", k.key))
                });
                diags.push(lints::diag(
                    lints::UNKNOWN_KEY,
                    a.key_span,
                    format!("unknown key `{key}`"),
                    help.or(Some(format!(
                        "known keys: {}",
                        KEYS.iter().map(|k| k.key).collect::<Vec<_>>().join(", ")
                    ))),
                ));
                return;
            }
            if let Some(prev) = seen.insert(key.clone(), a.key_span) {
                let _ = prev;
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    a.key_span,
                    format!("`{key}` is set twice"),
                    Some("remove one of the assignments".into()),
                ));
            }
            scope.keys.insert(
                key,
                Def {
                    value: a.value.clone(),
                    span: a.key_span,
                },
            );
        };
    match m {
        Member::Block(b) => {
            for a in &b.assigns {
                set_key(scope, format!("{}.{}", b.name, a.key), a, diags);
            }
        }
        Member::Assign(a) => set_key(scope, canonical(&a.key), a, diags),
        Member::Let(a) => {
            if NAMES.contains(&a.key.as_str()) {
                let what = match a.key.as_str() {
                    "g" => "set `gravity = …` to change it",
                    "dt" => "set `dt = …` (or `integrator.dt`) to change it",
                    "t_coll" => "set `contact.t_coll = …` to change it",
                    _ => "it is computed from the plan",
                };
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    a.key_span,
                    format!("`let {}` would shadow the built-in name `{}`", a.key, a.key),
                    Some(format!("use another name; {what}")),
                ));
                return;
            }
            if seen.insert(format!("let {}", a.key), a.key_span).is_some() {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    a.key_span,
                    format!("`let {}` is defined twice", a.key),
                    None,
                ));
            }
            if scope
                .lets
                .insert(
                    a.key.clone(),
                    Def {
                        value: a.value.clone(),
                        span: a.key_span,
                    },
                )
                .is_none()
                || own
            {
                scope.let_order.push((a.key.clone(), a.key_span, own));
            }
        }
        Member::Stage(s) => {
            if in_experiment && seen.insert(format!("stage {}", s.name), s.span).is_some() {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    s.span,
                    format!("stage `{}` is defined twice", s.name),
                    Some("give each stage its own name".into()),
                ));
                return;
            }
            // A stage replaces an imported one of the same name, in place.
            match scope.stages.iter_mut().find(|t| t.name == s.name) {
                Some(t) => *t = s.clone(),
                None => scope.stages.push(s.clone()),
            }
        }
        Member::Probe(p) => scope.probes.push(p.clone()),
        Member::Hook(h) => scope.hooks.push(h.clone()),
        Member::Sweep(s) => {
            if in_experiment && scope.sweep.is_some() && seen.contains_key("sweep") {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    s.span,
                    "a second `sweep` block",
                    Some("put all axes in one sweep".into()),
                ));
            }
            seen.insert("sweep".into(), s.span);
            scope.sweep = Some(s.clone());
        }
    }
}

/// Evaluation of names and expressions for one sweep point.
struct Eval<'a> {
    scope: &'a Scope,
    overrides: HashMap<String, Quantity>,
    memo: RefCell<HashMap<String, Option<Quantity>>>,
    visiting: RefCell<Vec<String>>,
    diags: RefCell<Vec<Diagnostic>>,
    used: &'a RefCell<HashSet<String>>,
}

impl Eval<'_> {
    fn err(&self, lint: Lint, span: Span, msg: impl Into<String>, help: Option<String>) {
        self.diags
            .borrow_mut()
            .push(lints::diag(lint, span, msg, help));
    }

    fn expr(&self, e: &Expr) -> Option<Quantity> {
        let map = |r: Result<Quantity, EvalError>, span: Span| match r {
            Ok(q) => Some(q),
            Err(EvalError::Dimension(m)) => {
                self.err(lints::DIMENSION, span, m, None);
                None
            }
            Err(EvalError::Arithmetic(m)) => {
                self.err(lints::ARITHMETIC, span, m, None);
                None
            }
        };
        match e {
            Expr::Quantity { value, span, .. } if !value.is_finite() => {
                self.err(
                    lints::ARITHMETIC,
                    *span,
                    "this number is too large for a float64",
                    None,
                );
                None
            }
            Expr::Quantity { unit, span, .. }
                if unit.iter().any(|(_, e)| e.unsigned_abs() > 12) =>
            {
                self.err(
                    lints::ARITHMETIC,
                    *span,
                    "a unit exponent above 12 (or too large to read) has no physical meaning",
                    Some("write the exponent you mean, e.g. `cm^2`".into()),
                );
                None
            }
            Expr::Quantity { value, unit, span } => match units::quantity(*value, unit) {
                Some(q) => Some(q),
                None => {
                    self.err(
                        lints::UNKNOWN_NAME,
                        *span,
                        "unknown unit",
                        Some("units: cm, mm, m, g, kg, s, ms, us, dyn, N, erg, J".into()),
                    );
                    None
                }
            },
            Expr::Path(p, span) => self.name(p, *span),
            Expr::Neg(a, _) => self.expr(a).map(|q| Quantity::new(-q.value, q.dim)),
            Expr::Binary(op, a, b, span) => {
                let (a, b) = (self.expr(a), self.expr(b));
                map(units::binary(*op, a?, b?), *span)
            }
            Expr::Call(name, args, span) => {
                let vals: Vec<Option<Quantity>> = args.iter().map(|a| self.expr(a)).collect();
                let vals: Option<Vec<Quantity>> = vals.into_iter().collect();
                map(units::call(name, &vals?), *span)
            }
        }
    }

    fn name(&self, p: &str, span: Span) -> Option<Quantity> {
        match p {
            "pi" => return Some(Quantity::number(std::f64::consts::PI)),
            "g" => return self.key("gravity", span),
            "t_coll" => return self.key("contact.t_coll", span),
            "dt" => return self.key("integrator.dt", span),
            "radius.mean" | "grains.radius.mean" => return self.radius(span).map(|r| r.0),
            "radius.half_width" | "grains.radius.half_width" => {
                return self.radius(span).map(|r| r.1);
            }
            "max_diameter" => {
                return self
                    .radius(span)
                    .map(|(m, h)| Quantity::new(2.0 * (m.value + h.value), Dim::LENGTH));
            }
            "mean_diameter" => {
                return self
                    .radius(span)
                    .map(|(m, _)| Quantity::new(2.0 * m.value, Dim::LENGTH));
            }
            "m_ave" => {
                let (r, _) = self.radius(span)?;
                let rho = self.key("grains.density", span)?;
                return Some(Quantity::new(
                    rho.value * std::f64::consts::PI * r.value * r.value,
                    Dim::MASS,
                ));
            }
            _ => {}
        }
        if let Some(q) = self.overrides.get(p) {
            self.used.borrow_mut().insert(p.to_string());
            return Some(*q);
        }
        if let Some(def) = self.scope.lets.get(p) {
            self.used.borrow_mut().insert(p.to_string());
            return self.memoized(&format!("let {p}"), span, || self.expr(&def.value.expr));
        }
        let key = canonical(p);
        if spec(&key).is_some() {
            if key == "grains.radius" {
                return self.radius(span).map(|r| r.0);
            }
            return self.key(&key, span);
        }
        let mut cands: Vec<&str> = NAMES.to_vec();
        cands.extend(KEYS.iter().map(|k| k.key));
        cands.extend(self.scope.lets.keys().map(|k| k.as_str()));
        self.err(
            lints::UNKNOWN_NAME,
            span,
            format!("unknown name `{p}`"),
            did_you_mean(p, cands).or(Some(
                "define it with `let` or use a key such as `grains.radius.mean`".into(),
            )),
        );
        None
    }

    fn memoized(
        &self,
        id: &str,
        span: Span,
        f: impl FnOnce() -> Option<Quantity>,
    ) -> Option<Quantity> {
        if let Some(v) = self.memo.borrow().get(id) {
            return *v;
        }
        let name = id.trim_start_matches("let ");
        let refused = if self.visiting.borrow().iter().any(|v| v == id) {
            Some((
                format!("`{name}` is defined in terms of itself"),
                "break the circular definition",
            ))
        } else if self.visiting.borrow().len() >= MAX_DEFINITION_DEPTH {
            Some((
                format!(
                    "`{name}` depends on a chain of more than {MAX_DEFINITION_DEPTH} definitions"
                ),
                "shorten the chain of `let`s (is it circular?)",
            ))
        } else {
            None
        };
        if let Some((msg, help)) = refused {
            self.err(lints::UNKNOWN_NAME, span, msg, Some(help.into()));
            return None;
        }
        self.visiting.borrow_mut().push(id.to_string());
        let v = f();
        self.visiting.borrow_mut().pop();
        self.memo.borrow_mut().insert(id.to_string(), v);
        v
    }

    /// The value of a key: a sweep override, its definition, or its default.
    fn key(&self, key: &str, span: Span) -> Option<Quantity> {
        if let Some(q) = self.overrides.get(key) {
            return Some(*q);
        }
        let sp = spec(key)?;
        self.memoized(key, span, || {
            let v = match self.scope.keys.get(key) {
                Some(def) => {
                    if def.value.pm.is_some() && key != "grains.radius" {
                        self.err(
                            lints::DIMENSION,
                            def.value.span,
                            format!("`{key}` takes a single value, not `a ± b`"),
                            None,
                        );
                    }
                    self.expr(&def.value.expr)?
                }
                None => match key {
                    "silo.wall_friction" => self.key("grains.friction", span)?,
                    "silo.base_height" => Quantity::new(0.0, Dim::LENGTH),
                    "integrator.dt" => {
                        Quantity::new(self.key("contact.t_coll", span)?.value / 150.0, Dim::TIME)
                    }
                    "neighbor.skin_factor" => Quantity::number(0.2),
                    "gravity" => Quantity::new(plan::STANDARD_GRAVITY, Dim::ACCELERATION),
                    "seed" => Quantity::number(1.0),
                    _ => return None, // missing: reported once by `lower`
                },
            };
            if v.dim != sp.dim {
                let at = self
                    .scope
                    .keys
                    .get(key)
                    .map(|d| d.value.span)
                    .unwrap_or(span);
                self.err(
                    lints::DIMENSION,
                    at,
                    format!("`{key}` must be {}, not {}", sp.dim, v.dim),
                    unit_hint_found(sp.dim, v.dim),
                );
                return None;
            }
            Some(v)
        })
    }

    /// (mean, half-width) of the radius distribution.
    fn radius(&self, span: Span) -> Option<(Quantity, Quantity)> {
        let mean = match self.overrides.get("grains.radius.mean") {
            Some(q) => *q,
            None => self.key("grains.radius", span)?,
        };
        let half = match self.overrides.get("grains.radius.half_width") {
            Some(q) => *q,
            None => match self
                .scope
                .keys
                .get("grains.radius")
                .and_then(|d| d.value.pm.clone())
            {
                Some(pm) => {
                    let h = self.memoized("grains.radius ±", span, || self.expr(&pm))?;
                    if h.dim != Dim::LENGTH {
                        self.err(
                            lints::DIMENSION,
                            pm.span(),
                            format!("the radius half-width must be a length, not {}", h.dim),
                            unit_hint_found(Dim::LENGTH, h.dim),
                        );
                        return None;
                    }
                    h
                }
                None => Quantity::new(0.0, Dim::LENGTH),
            },
        };
        Some((mean, half))
    }

    /// Evaluates `e` and requires dimension `dim`.
    fn expect(&self, e: &Expr, dim: Dim, what: &str) -> Option<f64> {
        let q = self.expr(e)?;
        if q.dim != dim {
            self.err(
                lints::DIMENSION,
                e.span(),
                format!("{what} must be {dim}, not {}", q.dim),
                unit_hint_found(dim, q.dim),
            );
            return None;
        }
        Some(q.value)
    }
}

/// How to fix a value of dimension `found` where `dim` is expected.
fn unit_hint_found(dim: Dim, found: Dim) -> Option<String> {
    if found == Dim::ONE || dim == Dim::ONE {
        return unit_hint(dim);
    }
    unit_hint(dim).map(|h| h.replacen("give it a unit", "write it with another unit", 1))
}

fn unit_hint(dim: Dim) -> Option<String> {
    let u = match dim {
        Dim::LENGTH => "cm",
        Dim::TIME => "s",
        Dim::MASS => "g",
        Dim::VELOCITY => "cm/s",
        Dim::ACCELERATION => "cm/s^2",
        Dim::AREAL_DENSITY => "g/cm^2",
        Dim::ENERGY => "J or erg",
        Dim::FORCE => "N or dyn",
        Dim::STIFFNESS => "g/s^2",
        Dim::DAMPING => "g/s",
        _ => return Some("write it without a unit".into()),
    };
    Some(format!("give it a unit, e.g. `{u}`"))
}

/// One mistake, one diagnostic: drops what follows from an error already reported.
/// - "does not set `K`" when a misspelt key's did-you-mean names `K` (the key is there, misspelt);
/// - an arithmetic or range error inside an imported file while the checked file itself has an
///   error (a value of the user's, e.g. a negative gravity under a library's `sqrt(g …)`, is the
///   cause; the library's line is not where to fix it).
fn drop_consequences(diags: &mut Vec<Diagnostic>) {
    let misspelt: Vec<String> = diags
        .iter()
        .filter(|d| d.code == lints::UNKNOWN_KEY.code)
        .filter_map(|d| d.help.clone())
        .collect();
    let own_error = diags.iter().any(|d| {
        d.severity == Severity::Error && d.span.file == 0 && d.code != lints::MISSING_REQUIRED.code
    });
    diags.retain(|d| {
        let set = (d.code == lints::MISSING_REQUIRED.code && d.message.contains("does not set"))
            .then(|| d.message.split('`').nth(3))
            .flatten();
        if set.is_some_and(|k| misspelt.iter().any(|h| h.contains(&format!("`{k}`")))) {
            return false;
        }
        !(own_error
            && d.span.file != 0
            && (d.code == lints::ARITHMETIC.code || d.code == lints::OUT_OF_RANGE.code))
    });
}

fn dedup(diags: &mut Vec<Diagnostic>) {
    let mut seen = HashSet::new();
    diags.retain(|d| seen.insert((d.code, d.span, d.message.clone())));
    diags.sort_by_key(|d| (d.span.file, d.span.start));
}

/// Stage kinds and their keys.
fn stage_keys(kind: &str) -> &'static [&'static str] {
    match kind {
        "fill" => &["lattice", "spacing", "speed"],
        "settle" => &["max_time"],
        "lower" => &["base_velocity", "duration", "distance"],
        "custom" => &["duration", "base_velocity"],
        _ => &[],
    }
}

const STAGE_KINDS: &[&str] = &["fill", "settle", "lower", "custom"];
const PROBES: &[&str] = &[
    "wall_forces",
    "wall_profile",
    "stress_field",
    "wall_force_distribution",
    "psi6",
    "snapshot",
];
const HOOK_POINTS: &[&str] = &["on_stage_start", "on_stage_end", "on_sample"];

#[allow(clippy::too_many_arguments)]
fn lower(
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
    Some(Lowered {
        name: name.to_string(),
        plans,
    })
}

fn lower_point(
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
fn fastest_contact(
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
fn cadence(ev: &Eval, e: &Expr, dt: Option<f64>) -> Option<u64> {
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

fn lower_probe(ev: &Eval, p: &ast::Probe, dt: Option<f64>) -> Option<plan::Probe> {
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

/// Compiles inline rhai and reports errors at the `.silo` position of the offending line.
fn compile_rhai(ev: &Eval, src: &str, body: Span, sources: &Sources) {
    let _ = sources;
    for p in crate::hooks::check(src) {
        let (line, col) = (p.line, p.col);
        let mut offset = body.start;
        for (i, l) in src.split_inclusive('\n').enumerate() {
            if i + 1 == line {
                offset += l
                    .char_indices()
                    .nth(col.saturating_sub(1))
                    .map(|(b, _)| b)
                    .unwrap_or(0);
                break;
            }
            offset += l.len();
        }
        let end = (offset + 1).min(body.end.max(offset));
        ev.err(
            if p.syntax {
                lints::RHAI
            } else {
                lints::HOOK_API
            },
            Span::new(body.file, offset, end),
            p.message,
            p.help,
        );
    }
}
