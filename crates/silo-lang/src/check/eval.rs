//! Evaluation: names resolved lazily with units, memoised, bounded in depth.

use super::*;

/// Evaluation of names and expressions for one sweep point.
pub(super) struct Eval<'a> {
    pub(super) scope: &'a Scope,
    pub(super) overrides: HashMap<String, Quantity>,
    pub(super) memo: RefCell<HashMap<String, Option<Quantity>>>,
    pub(super) visiting: RefCell<Vec<String>>,
    pub(super) diags: RefCell<Vec<Diagnostic>>,
    pub(super) used: &'a RefCell<HashSet<String>>,
    /// Where the experiment is written: the place of a diagnostic with no key of its own.
    pub(super) exp_span: Span,
}

impl Eval<'_> {
    pub(super) fn err(&self, lint: Lint, span: Span, msg: impl Into<String>, help: Option<String>) {
        self.diags
            .borrow_mut()
            .push(lints::diag(lint, span, msg, help));
    }

    pub(super) fn expr(&self, e: &Expr) -> Option<Quantity> {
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

    pub(super) fn name(&self, p: &str, span: Span) -> Option<Quantity> {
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
            if def.value.pm.is_some() {
                // A name stands for one value: its spread would be dropped without a word.
                self.err(
                    lints::DIMENSION,
                    def.value.span,
                    format!("`let {p}` has a spread (`a ± b`), but a name stands for one value"),
                    Some(
                        "only `grains.radius` takes `a ± b`: write it there (`radius = 0.5 cm +- 0.1 cm`), or drop the spread"
                            .into(),
                    ),
                );
                return None;
            }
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

    pub(super) fn memoized(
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
    pub(super) fn key(&self, key: &str, span: Span) -> Option<Quantity> {
        if let Some(q) = self.overrides.get(key) {
            return Some(*q);
        }
        if CHOICE_KEYS.contains(&key) {
            self.err(
                lints::DIMENSION,
                span,
                format!("`{key}` names a rule, not a number: it cannot be used in an expression"),
                None,
            );
            return None;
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
    pub(super) fn radius(&self, span: Span) -> Option<(Quantity, Quantity)> {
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
    pub(super) fn expect(&self, e: &Expr, dim: Dim, what: &str) -> Option<f64> {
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
pub(super) fn unit_hint_found(dim: Dim, found: Dim) -> Option<String> {
    if found == Dim::ONE || dim == Dim::ONE {
        return unit_hint(dim);
    }
    unit_hint(dim).map(|h| h.replacen("give it a unit", "write it with another unit", 1))
}

pub(super) fn unit_hint(dim: Dim) -> Option<String> {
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
