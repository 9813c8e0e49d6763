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
    /// The value of every `let` in scope at the first sweep point, in definition order: name,
    /// value in CGS, unit (`""` for a number), for editors; a `let` that does not evaluate is
    /// left out.
    pub lets: Vec<(String, f64, String)>,
    /// Where each key in scope was last set (its value's place in [`Checked::sources`]: the
    /// experiment's file, an import, or a `--set`), sorted by key, for editors.
    pub keys: Vec<(String, Span)>,
}

mod eval;
mod keys;
mod lower;
mod placement;
mod rhai;
mod scope;
mod stage;
mod sweep;

use eval::*;
use keys::*;
use lower::*;
use placement::*;
use rhai::*;
use scope::*;
use stage::*;
use sweep::*;

/// The byte offset of 1-based `line`, `col` (in characters) in `text` (its end if past it).
fn byte_offset(text: &str, line: usize, col: usize) -> usize {
    let mut offset = 0;
    for (i, l) in text.split_inclusive('\n').enumerate() {
        if i + 1 == line {
            return offset
                + l.char_indices()
                    .nth(col.saturating_sub(1))
                    .map_or(l.len(), |(b, _)| b);
        }
        offset += l.len();
    }
    text.len()
}

/// Checks the file `root` and everything it imports (a `.rhai` file: as a hook's code).
pub fn check(root: &str, loader: &dyn Loader) -> Checked {
    check_with(root, loader, &[])
}

/// Checks the file `root` with command-line overrides (`--set KEY=VALUE`, see
/// [`crate::overrides`]) applied to every experiment after its own members.
pub fn check_with(root: &str, loader: &dyn Loader, overrides: &[String]) -> Checked {
    let loader = &crate::loader::LineEnds(loader);
    let mut out = Checked::default();
    let mut diags = Vec::new();
    let text = match loader.load(root, None) {
        Ok((name, text)) => {
            out.sources.add(name, text.clone());
            text
        }
        Err(why) => {
            out.sources.add(root, "");
            // The message of a file that was found but not read says its own fix (not UTF-8,
            // too large).
            let help = why
                .starts_with("cannot read")
                .then(|| "check the path".into());
            out.diagnostics.push(lints::diag(
                lints::IMPORT_MISSING,
                Span::new(0, 0, 0),
                why,
                help,
            ));
            return out;
        }
    };
    if root.ends_with(".rhai") {
        // A hook file on its own: its code against the host API, at its own lines.
        for p in crate::hooks::check(&text) {
            let start = byte_offset(&text, p.line, p.col);
            let end = (start + 1).min(text.len()).max(start);
            out.diagnostics.push(lints::diag(
                lints::of_hook_problem(&p),
                Span::new(0, start, end),
                p.message,
                p.help,
            ));
        }
        return out;
    }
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
    let mut graph = ImportGraph::default();
    load_imports(
        &root_ast,
        0,
        loader,
        &mut out.sources,
        &mut stack,
        &mut loaded,
        &mut graph,
        &mut defaults,
        &mut diags,
    );
    import_conflicts(&defaults, &root_ast, &graph, &out.sources, &mut diags);
    let import_failed = diags
        .iter()
        .any(|d| d.code == lints::IMPORT_MISSING.code || d.code == lints::SYNTAX.code);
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
        if import_failed {
            // What a file that could not be imported would have set is not missing twice.
            own.retain(|d| d.code != lints::MISSING_REQUIRED.code);
        }
        diags.extend(own);
    }
    dedup(&mut diags);
    out.diagnostics = diags;
    if out.has_errors() {
        out.experiments.clear();
    }
    out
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

/// What the language knows by name, for editors (`silo lsp`'s completion and hover): the
/// settable keys with their dimension, stage kinds and their settings, probe kinds, hook points
/// and the units.
pub mod vocabulary {
    use crate::units::Dim;

    /// Every settable key (full name) and its dimension.
    pub fn keys() -> impl Iterator<Item = (&'static str, Dim)> {
        super::keys::KEYS.iter().map(|k| (k.key, k.dim))
    }
    /// Stage kinds.
    pub const STAGE_KINDS: &[&str] = super::keys::STAGE_KINDS;
    /// The settings of a stage of `kind`.
    pub fn stage_keys(kind: &str) -> &'static [&'static str] {
        super::keys::stage_keys(kind)
    }
    /// Probe kinds.
    pub const PROBES: &[&str] = super::keys::PROBES;
    /// The settings a probe of `kind` takes (besides `every` and `on`).
    pub fn probe_args(kind: &str) -> &'static [&'static str] {
        super::keys::probe_args(kind)
    }
    /// Hook points.
    pub const HOOK_POINTS: &[&str] = super::keys::HOOK_POINTS;
    /// The unit names the grammar knows.
    pub const UNITS: &[&str] = &[
        "µs", "us", "ms", "s", "mm", "cm", "m", "g", "kg", "dyn", "erg", "N", "J", "rad",
    ];
}
