//! Hooks compiled at check time (E0601) and checked against the host API (E0602).

use super::*;

/// Compiles inline rhai and reports errors at the `.silo` position of the offending line.
pub(super) fn compile_rhai(ev: &Eval, src: &str, body: Span, sources: &Sources) {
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
