//! The scope of one experiment: imports loaded depth first, members merged (later definitions
//! override earlier ones by key), command-line overrides applied.

use super::*;

#[derive(Clone)]
pub(super) struct Def {
    pub(super) value: ast::Value,
    pub(super) span: Span,
}

/// Everything defined for one experiment, after merging imports, top-level defaults and the
/// experiment's own members (later definitions override earlier ones by key).
#[derive(Default)]
pub(super) struct Scope {
    pub(super) keys: HashMap<String, Def>,
    pub(super) lets: HashMap<String, Def>,
    pub(super) let_order: Vec<(String, Span, bool)>,
    pub(super) stages: Vec<ast::Stage>,
    pub(super) probes: Vec<ast::Probe>,
    pub(super) hooks: Vec<ast::Hook>,
    pub(super) sweep: Option<ast::Sweep>,
}

/// Applies `--set` overrides to an experiment's scope: a key or `let` replaces its value (and
/// a sweep axis over it), a stage setting replaces or adds that setting, an axis replaces or
/// adds that axis.
pub(super) fn apply_overrides(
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

/// Who imports whom: file index → the files it imports directly, and each file's first
/// importer with the span of that `import`.
#[derive(Default)]
pub(super) struct ImportGraph {
    edges: HashMap<usize, Vec<usize>>,
    parent: HashMap<usize, (usize, Span)>,
    index_of: HashMap<String, usize>,
}

impl ImportGraph {
    /// Whether `from` imports `to`, directly or through other files (or is it).
    fn reaches(&self, from: usize, to: usize) -> bool {
        let mut todo = vec![from];
        let mut seen = HashSet::new();
        while let Some(f) = todo.pop() {
            if f == to {
                return true;
            }
            if seen.insert(f) {
                todo.extend(self.edges.get(&f).into_iter().flatten().copied());
            }
        }
        false
    }
}

#[allow(clippy::too_many_arguments)]
pub(super) fn load_imports(
    file: &ast::File,
    file_index: usize,
    loader: &dyn Loader,
    sources: &mut Sources,
    stack: &mut Vec<String>,
    loaded: &mut HashSet<String>,
    graph: &mut ImportGraph,
    defaults: &mut Vec<(Member, bool)>,
    diags: &mut Vec<Diagnostic>,
) {
    let mut here: HashMap<String, Span> = HashMap::new();
    for imp in &file.imports {
        let from = stack.last().cloned();
        match loader.load(&imp.path, from.as_deref()) {
            Err(why) => {
                // A file found but not read (not UTF-8, too large) has its fix in the message.
                let help = did_you_mean(
                    &imp.path,
                    crate::loader::STDLIB.iter().map(|(p, _)| *p),
                )
                .filter(|_| imp.path.starts_with("std/"))
                .or_else(|| {
                    (why.starts_with("cannot read") || why.starts_with("the standard library"))
                        .then(|| "standard-library modules start with `std/`; other paths are relative to the importing file".into())
                });
                diags.push(lints::diag(lints::IMPORT_MISSING, imp.span, why, help))
            }
            Ok((name, text)) => {
                if stack.contains(&name) {
                    let chain = stack
                        .iter()
                        .chain(std::iter::once(&name))
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(" → ");
                    diags.push(lints::diag(
                        lints::IMPORT_CYCLE,
                        imp.span,
                        format!("import cycle: {chain}"),
                        Some("remove one of the imports".into()),
                    ));
                    continue;
                }
                if let Some(first) = here.insert(name.clone(), imp.span) {
                    let (line, _) = sources.line_col(first.file, first.start);
                    diags.push(lints::diag(
                        lints::DUPLICATE_IMPORT,
                        imp.span,
                        format!("`{}` is already imported on line {line}", imp.path),
                        Some("remove this import: a file is read once".into()),
                    ));
                    continue;
                }
                if !loaded.insert(name.clone()) {
                    // Already imported elsewhere: its defaults are in place.
                    if let Some(&idx) = graph.index_of.get(&name) {
                        graph.edges.entry(file_index).or_default().push(idx);
                    }
                    continue;
                }
                let idx = sources.add(name.clone(), text.clone());
                graph.index_of.insert(name.clone(), idx);
                graph.parent.insert(idx, (file_index, imp.span));
                graph.edges.entry(file_index).or_default().push(idx);
                match crate::parse::parse(&text, idx) {
                    Err(d) => diags.push(d),
                    Ok(ast) => {
                        if !ast.experiments.is_empty() {
                            let names: Vec<String> = ast
                                .experiments
                                .iter()
                                .map(|e| format!("`{}`", e.name))
                                .collect();
                            diags.push(lints::diag(
                                lints::IMPORTED_EXPERIMENT,
                                imp.span,
                                format!(
                                    "`{}` defines experiment{} {}, which an import does not bring \
                                     in: only the file's top-level settings are used",
                                    imp.path,
                                    if names.len() == 1 { "" } else { "s" },
                                    names.join(", ")
                                ),
                                Some(format!(
                                    "run `silo run {}` for its experiments, or copy the one you \
                                     want into this file",
                                    imp.path
                                )),
                            ));
                        }
                        stack.push(name);
                        load_imports(
                            &ast, idx, loader, sources, stack, loaded, graph, defaults, diags,
                        );
                        stack.pop();
                        defaults.extend(ast.defaults.into_iter().map(|m| (m, false)));
                    }
                }
            }
        }
    }
}

pub(super) fn add_member(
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
            // Set twice in one file is a mistake; set again by a file that imports the one that
            // set it is an override (a library on top of std changes std's value).
            if seen
                .insert(format!("{}\u{0}{key}", a.key_span.file), a.key_span)
                .is_some()
            {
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
            // A top-level key (`gravity`, `seed`) or a block's name: expressions would see the
            // `let` while the engine uses the key (`let gravity = 500 cm/s^2` changes nothing
            // but what `sqrt(4 * gravity * r)` computes).
            if let Some(k) = spec(&a.key).filter(|k| !k.key.contains('.')) {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    a.key_span,
                    format!(
                        "`let {}` takes the name of the key `{}`: expressions would see this \
                         value while the engine uses the key's",
                        a.key, k.key
                    ),
                    Some(format!(
                        "to change the key, write `{} = …` (without `let`); otherwise use another name",
                        k.key
                    )),
                ));
                return;
            }
            if crate::parse::BLOCK_NAMES.contains(&a.key.as_str()) {
                diags.push(lints::diag(
                    lints::DUPLICATE,
                    a.key_span,
                    format!("`let {}` takes the name of the block `{}`", a.key, a.key),
                    Some(format!(
                        "use another name; the block's keys are written `{}.KEY`",
                        a.key
                    )),
                ));
                return;
            }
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
            if seen
                .insert(format!("{}\u{0}let {}", a.key_span.file, a.key), a.key_span)
                .is_some()
            {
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
            if let Some(prev) = &scope.sweep
                && prev.span.file != s.span.file
                && !prev.axes.is_empty()
            {
                let names: Vec<String> = prev.axes.iter().map(|a| format!("`{}`", a.key)).collect();
                diags.push(lints::diag(
                    lints::SWEEP_REPLACED,
                    s.span,
                    format!(
                        "this sweep replaces the imported sweep over {} whole: those axes are no longer swept",
                        names.join(", ")
                    ),
                    Some("repeat the imported axes here to keep them, or set them to one value to mean it".into()),
                ));
            }
            seen.insert("sweep".into(), s.span);
            scope.sweep = Some(s.clone());
        }
    }
}

/// The keys, `let`s and stages a member sets, each with its span.
fn member_sets(m: &Member) -> Vec<(String, Span)> {
    match m {
        Member::Block(b) => b
            .assigns
            .iter()
            .map(|a| (format!("{}.{}", b.name, a.key), a.key_span))
            .collect(),
        Member::Assign(a) => vec![(canonical(&a.key), a.key_span)],
        Member::Let(a) => vec![(format!("let {}", a.key), a.key_span)],
        Member::Stage(s) => vec![(format!("stage {}", s.name), s.span)],
        _ => vec![],
    }
}

/// Two imports that set the same key, where the later one does not import the earlier (siblings,
/// or a library imported after the user's material): the earlier value is lost without a word.
/// Reported at the `import` that brings the winner in, in the file that imports both, unless the
/// checked file sets the key itself (then its own value decides).
pub(super) fn import_conflicts(
    defaults: &[(Member, bool)],
    root: &ast::File,
    graph: &ImportGraph,
    sources: &Sources,
    diags: &mut Vec<Diagnostic>,
) {
    let mut root_sets: HashSet<String> = HashSet::new();
    for m in root
        .defaults
        .iter()
        .chain(root.experiments.iter().flat_map(|e| e.members.iter()))
    {
        root_sets.extend(member_sets(m).into_iter().map(|(k, _)| k));
    }
    let mut setters: Vec<(String, Vec<Span>)> = Vec::new();
    for (m, _) in defaults {
        for (key, span) in member_sets(m) {
            if span.file == 0 {
                continue;
            }
            match setters.iter_mut().find(|(k, _)| *k == key) {
                Some((_, v)) => v.push(span),
                None => setters.push((key, vec![span])),
            }
        }
    }
    for (key, spans) in setters {
        if root_sets.contains(&key) {
            continue;
        }
        let Some(winner) = spans.last().copied() else {
            continue;
        };
        let Some(lost) = spans
            .iter()
            .rev()
            .find(|s| s.file != winner.file && !graph.reaches(winner.file, s.file))
        else {
            continue;
        };
        // The import that brings the winner in, in the nearest file that also reaches the loser.
        let mut x = winner.file;
        let at = loop {
            match graph.parent.get(&x) {
                Some(&(p, span)) if graph.reaches(p, lost.file) => break Some(span),
                Some(&(p, _)) => x = p,
                None => break None,
            }
        };
        let Some(at) = at else { continue };
        let place = |s: &Span| {
            let (line, _) = sources.line_col(s.file, s.start);
            format!("`{}` line {line}", sources.files[s.file].0)
        };
        let (what, fix) = match key
            .strip_prefix("let ")
            .map(|n| ("let", n))
            .or_else(|| key.strip_prefix("stage ").map(|n| ("stage", n)))
        {
            Some(("let", n)) => (format!("`let {n}`"), format!("`let {n} = …`")),
            Some((_, n)) => (format!("stage `{n}`"), format!("`stage {n} {{ … }}`")),
            None => (format!("`{key}`"), format!("`{key} = …`")),
        };
        diags.push(lints::diag(
            lints::IMPORT_OVERRIDE,
            at,
            format!(
                "{what} set in {} is overridden by {}, imported after it",
                place(lost),
                place(&winner)
            ),
            Some(format!(
                "write {fix} in this file to say which value you mean, or import `{}` from `{}` \
                 so that the later file overrides it knowingly",
                sources.files[lost.file].0, sources.files[winner.file].0
            )),
        ));
    }
}
