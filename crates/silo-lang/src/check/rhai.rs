//! Hooks lowered (point, stage, cadence, inline or imported code), compiled at check time (E0601)
//! and checked against the host API (E0602).

use super::*;

/// The one-character span of (`line`, `col`) (1-based, in characters) of inline rhai `src`,
/// whose body sits at `body` in the `.silo` file.
pub(super) fn inline_span(src: &str, body: Span, (line, col): (usize, usize)) -> Span {
    let mut offset = body.start;
    for (i, l) in src.split_inclusive('\n').enumerate() {
        if i + 1 == line {
            offset += l
                .char_indices()
                .nth(col.saturating_sub(1))
                .map_or(0, |(b, _)| b);
            break;
        }
        offset += l.len();
    }
    Span::new(body.file, offset, (offset + 1).min(body.end.max(offset)))
}

/// Compiles inline rhai and reports errors at the `.silo` position of the offending line.
pub(super) fn compile_rhai(ev: &Eval, src: &str, body: Span, sources: &Sources) {
    let _ = sources;
    for p in crate::hooks::check(src) {
        ev.err(
            lints::of_hook_problem(&p),
            inline_span(src, body, (p.line, p.col)),
            p.message,
            p.help,
        );
    }
}

/// Lowers one hook (`in_stage`: the stage it is written in, `stage_names`: the experiment's); `None` (with a diagnostic) when
/// it cannot be.
pub(super) fn lower_hook(
    ev: &Eval,
    h: &ast::Hook,
    in_stage: Option<String>,
    stage_names: &[&str],
    dt: Option<Quantity>,
    loader: &dyn Loader,
    sources: &mut Sources,
) -> Option<plan::Hook> {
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
            return None;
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
                            lints::of_hook_problem(&p),
                            *span,
                            format!("{fname}:{}:{}: {}", p.line, p.col, p.message),
                            p.help,
                        );
                    }
                    (text, format!("{fname}:1"))
                }
                Err(why) => {
                    ev.err(lints::IMPORT_MISSING, *span, why, None);
                    return None;
                }
            }
        }
    };
    Some(plan::Hook {
        point,
        stage,
        every,
        source,
        origin,
    })
}
