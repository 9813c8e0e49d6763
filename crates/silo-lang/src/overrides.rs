//! `--set KEY=VALUE`: command-line overrides of keys, `let`s, stage settings and sweep axes,
//! parsed as `.silo` text (so they are unit-checked and linted like the file itself) and
//! applied after the experiment's own members.

use crate::ast::{self, Member};
use crate::diag::{Diagnostic, Sources, Span};
use crate::lints;

/// One parsed override: where it came from and what it sets.
pub(crate) struct Override {
    /// The text as given (`grains.count=400`).
    pub text: String,
    /// What it sets.
    pub what: Target,
}

/// What an override replaces.
pub(crate) enum Target {
    /// A key (`grains.count`, `seed`, `dt`) or a `let` of the file: replaces its value, and
    /// removes a sweep axis over it.
    Key(ast::Assign),
    /// A setting of a stage (`stage.lower.duration`), or its `until` condition.
    Stage(ast::Stage),
    /// A sweep axis (`seed=1..=4`, `grains.count=[400, 800]`): replaces the axis or adds one.
    Axis(ast::SweepAxis),
}

/// Parses `--set` texts; each gets a source of its own (named `--set TEXT`), so diagnostics
/// point into it.
pub(crate) fn parse(
    texts: &[String],
    sources: &mut Sources,
    diags: &mut Vec<Diagnostic>,
) -> Vec<Override> {
    let mut out = Vec::new();
    for text in texts {
        let Some((key, value)) = text.split_once('=') else {
            let idx = sources.add(format!("--set {text}"), text.clone());
            diags.push(lints::diag(
                lints::BAD_OVERRIDE,
                Span::new(idx, 0, text.len()),
                format!("`--set {text}` has no `=`"),
                Some(
                    "write --set KEY=VALUE, e.g. --set grains.count=400 or --set seed=1..=4".into(),
                ),
            ));
            continue;
        };
        let (key, value) = (key.trim(), value.trim());
        let swept = value.contains("..=") || value.starts_with('[');
        let snippet = if let Some(rest) = key.strip_prefix("stage.") {
            match rest.split_once('.') {
                Some((stage, "until")) => format!("stage {stage} {{ until {value} }}"),
                Some((stage, "check")) => {
                    let every = value.strip_prefix("every").unwrap_or(value).trim_start();
                    format!("stage {stage} {{ check every {every} }}")
                }
                Some((stage, k)) => format!("stage {stage} {{ {k} = {value} }}"),
                None => {
                    let idx = sources.add(format!("--set {text}"), text.clone());
                    diags.push(lints::diag(
                        lints::BAD_OVERRIDE,
                        Span::new(idx, 0, key.len()),
                        format!("`{key}` names a stage but not what to set in it"),
                        Some(format!(
                            "write --set {key}.KEY=VALUE, e.g. --set {key}.duration=1 s"
                        )),
                    ));
                    continue;
                }
            }
        } else if swept {
            format!("sweep {{ {key} = {value} }}")
        } else {
            format!("{key} = {value}")
        };
        let idx = sources.add(format!("--set {text}"), snippet.clone());
        let file = match crate::parse::parse(&snippet, idx) {
            Ok(f) => f,
            Err(d) => {
                diags.push(d);
                continue;
            }
        };
        let single =
            file.defaults.len() == 1 && file.experiments.is_empty() && file.imports.is_empty();
        let what = match file.defaults.into_iter().next() {
            Some(Member::Assign(a)) if single => Target::Key(a),
            Some(Member::Stage(s))
                if single
                    && s.assigns.len() + usize::from(s.until.is_some()) + s.check.len() == 1 =>
            {
                Target::Stage(s)
            }
            Some(Member::Sweep(mut s)) if single && s.axes.len() == 1 => {
                Target::Axis(s.axes.remove(0))
            }
            _ => {
                diags.push(lints::diag(
                    lints::BAD_OVERRIDE,
                    Span::new(idx, 0, snippet.len()),
                    format!("`--set {text}` is not KEY=VALUE"),
                    Some("e.g. --set grains.count=400, --set seed=1..=4, --set stage.lower.duration=1.5 s".into()),
                ));
                continue;
            }
        };
        out.push(Override {
            text: text.clone(),
            what,
        });
    }
    out
}
