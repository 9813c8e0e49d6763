//! What the server reads from a document's text: positions (LSP counts UTF-16 code units),
//! the word and the block at the cursor, hover text, completions, definitions, symbols.

use lsp_types::*;
use silo_lang::check::vocabulary;

/// The byte offset of an LSP position (line, UTF-16 column) in `text`, clamped to the text.
pub fn position_to_offset(text: &str, p: Position) -> usize {
    let mut line = 0u32;
    let mut start = 0usize;
    if p.line > 0 {
        for (i, b) in text.bytes().enumerate() {
            if b == b'\n' {
                line += 1;
                if line == p.line {
                    start = i + 1;
                    break;
                }
            }
        }
        if line < p.line {
            return text.len();
        }
    }
    let mut units = 0u32;
    for (i, c) in text[start..].char_indices() {
        if units >= p.character || c == '\n' {
            return start + i;
        }
        units += c.len_utf16() as u32;
    }
    text.len()
}

/// The LSP position of byte `offset` in `text`.
pub fn offset_to_position(text: &str, offset: usize) -> Position {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() as u32;
    let col = before
        .rsplit('\n')
        .next()
        .unwrap_or("")
        .chars()
        .map(|c| c.len_utf16() as u32)
        .sum();
    Position::new(line, col)
}

fn is_word(c: char) -> bool {
    c.is_alphanumeric() || c == '_' || c == '.'
}

/// The word (a key path or name) around byte `at`, and its byte range.
fn word_at(text: &str, at: usize) -> Option<(&str, usize, usize)> {
    let mut s = at.min(text.len());
    while s > 0 {
        let c = text[..s].chars().next_back()?;
        if !is_word(c) {
            break;
        }
        s -= c.len_utf8();
    }
    let mut e = at.min(text.len());
    while let Some(c) = text[e..].chars().next() {
        if !is_word(c) {
            break;
        }
        e += c.len_utf8();
    }
    (e > s).then(|| (&text[s..e], s, e))
}

/// The text before byte `at` with comments and strings blanked out (so that braces in them
/// do not count), one byte per byte.
fn code_before(text: &str, at: usize) -> String {
    let mut out = String::with_capacity(at);
    let (mut in_str, mut in_comment) = (false, false);
    let b = text.as_bytes();
    let mut i = 0;
    while i < at.min(b.len()) {
        let c = b[i];
        if c == b'\n' {
            in_comment = false;
            in_str = false;
        } else if !in_str && (c == b'#' || (c == b'/' && b.get(i + 1) == Some(&b'/'))) {
            in_comment = true;
        } else if !in_comment && c == b'"' {
            in_str = !in_str;
            out.push('"');
            i += 1;
            continue;
        }
        out.push(if in_comment || (in_str && c != b'\n') || !c.is_ascii() {
            ' '
        } else {
            c as char
        });
        i += 1;
    }
    out
}

/// The blocks open at byte `at`, outermost first: the words before each unclosed `{`
/// (`["experiment", "demo"]`, `["stage", "lower"]`, `["grains"]`, `["sweep"]`, …).
fn open_blocks(text: &str, at: usize) -> Vec<Vec<String>> {
    let code = code_before(text, at);
    let mut stack: Vec<Vec<String>> = Vec::new();
    let b = code.as_bytes();
    for (i, &c) in b.iter().enumerate() {
        match c {
            b'{' => {
                // The words on this line before the brace (`stage fill`, `grains`, `rhai`).
                let line_start = code[..i]
                    .rfind(['\n', ';', '}'])
                    .map(|k| k + 1)
                    .unwrap_or(0);
                let head: Vec<String> = code[line_start..i]
                    .split(|c: char| !is_word(c))
                    .filter(|w| !w.is_empty())
                    .map(str::to_string)
                    .collect();
                stack.push(head);
            }
            b'}' => {
                stack.pop();
            }
            _ => {}
        }
    }
    stack
}

const BLOCKS: [&str; 5] = ["silo", "grains", "contact", "integrator", "neighbor"];

/// The block name (`silo`, …) or stage head at the innermost open brace.
fn context(text: &str, at: usize) -> Option<Vec<String>> {
    open_blocks(text, at).pop()
}

/// One row of docs/language.md's key table: unit, default, meaning.
struct KeyDoc {
    unit: String,
    default: String,
    meaning: String,
}

/// docs/language.md's "### Keys" table, the one source of the keys' documentation: a key's
/// hover is its row.
const LANGUAGE_MD: &str = include_str!("../../../docs/language.md");

fn key_docs() -> Vec<(String, KeyDoc)> {
    let mut out = Vec::new();
    let Some(start) = LANGUAGE_MD.find("### Keys") else {
        return out;
    };
    for line in LANGUAGE_MD[start..].lines().skip(1) {
        if line.starts_with("###") {
            break;
        }
        let cells: Vec<&str> = line
            .trim()
            .trim_matches('|')
            .split('|')
            .map(str::trim)
            .collect();
        if cells.len() < 4 || cells[0] == "key" || cells[0].starts_with("---") {
            continue;
        }
        for key in cells[0].split('`').skip(1).step_by(2) {
            let key = key.split_whitespace().next().unwrap_or(key);
            out.push((
                key.to_string(),
                KeyDoc {
                    unit: cells[1].to_string(),
                    default: cells[2].to_string(),
                    meaning: cells[3].to_string(),
                },
            ));
        }
    }
    out
}

/// The documented keys (full names), for the test that every key has its row.
#[cfg(test)]
fn documented_keys() -> Vec<String> {
    key_docs().into_iter().map(|(k, _)| k).collect()
}

/// Hover at `p`: a key's documentation, a `let`'s definition.
pub fn hover(text: &str, p: Position) -> Option<Hover> {
    let at = position_to_offset(text, p);
    let (word, s, e) = word_at(text, at)?;
    let range = Some(Range {
        start: offset_to_position(text, s),
        end: offset_to_position(text, e),
    });
    let ctx = context(text, at).unwrap_or_default();
    let mut candidates = vec![word.to_string()];
    if let Some(b) = ctx.first().filter(|b| BLOCKS.contains(&b.as_str())) {
        candidates.insert(0, format!("{b}.{word}"));
    }
    if word == "dt" {
        candidates.push("integrator.dt".into());
    }
    let docs = key_docs();
    for c in &candidates {
        if let Some((k, d)) = docs.iter().find(|(k, _)| k == c) {
            let dim = vocabulary::keys()
                .find(|(n, _)| n == k)
                .map(|(_, d)| format!(" — {}", d.cgs_unit()))
                .unwrap_or_default();
            let value = format!(
                "**`{k}`**{dim}\n\nunit: {} · default: {}\n\n{}",
                d.unit, d.default, d.meaning
            );
            return Some(Hover {
                contents: HoverContents::Markup(MarkupContent {
                    kind: MarkupKind::Markdown,
                    value,
                }),
                range,
            });
        }
    }
    // A `let` name: its definition line.
    if let Some(def) = let_definition(text, word) {
        let line = text[def..].lines().next().unwrap_or("").trim();
        return Some(Hover {
            contents: HoverContents::Markup(MarkupContent {
                kind: MarkupKind::Markdown,
                value: format!("```silo\n{line}\n```"),
            }),
            range,
        });
    }
    if vocabulary::PROBES.contains(&word) {
        return Some(Hover {
            contents: HoverContents::Markup(MarkupContent {
                kind: MarkupKind::Markdown,
                value: format!("probe **`{word}`** (docs/outputs.md lists its table)"),
            }),
            range,
        });
    }
    None
}

/// The byte offset of `let NAME` in `text`, if defined there.
fn let_definition(text: &str, name: &str) -> Option<usize> {
    let code = code_before(text, text.len());
    let mut from = 0;
    while let Some(k) = code[from..].find("let ") {
        let at = from + k;
        let rest = code[at + 4..].trim_start();
        let off = at + 4 + (code[at + 4..].len() - rest.len());
        let word: String = rest.chars().take_while(|c| is_word(*c)).collect();
        let boundary = at == 0 || !is_word(code[..at].chars().next_back().unwrap_or(' '));
        if boundary && word == name {
            return Some(off);
        }
        from = at + 4;
    }
    None
}

/// Go to definition: a `let` name → its `let`; an import string → the file.
pub fn definition(path: &str, text: &str, p: Position) -> Option<(String, Range)> {
    let at = position_to_offset(text, p);
    // Inside `import "…"`?
    let line_start = text[..at].rfind('\n').map(|k| k + 1).unwrap_or(0);
    let line_end = text[at..].find('\n').map(|k| at + k).unwrap_or(text.len());
    let line = &text[line_start..line_end];
    if line.trim_start().starts_with("import")
        && let (Some(a), Some(b)) = (line.find('"'), line.rfind('"'))
        && b > a
    {
        let target = &line[a + 1..b];
        if target.starts_with("std/") {
            return None;
        }
        let full = silo_lang::loader::resolve(target, Some(path))
            .to_string_lossy()
            .into_owned();
        return Some((full, Range::default()));
    }
    let (word, _, _) = word_at(text, at)?;
    let def = let_definition(text, word)?;
    Some((
        path.to_string(),
        Range {
            start: offset_to_position(text, def),
            end: offset_to_position(text, def + word.len()),
        },
    ))
}

fn item(label: &str, kind: CompletionItemKind, detail: Option<String>) -> CompletionItem {
    CompletionItem {
        label: label.to_string(),
        kind: Some(kind),
        detail,
        ..Default::default()
    }
}

/// Completions at `p`.
pub fn complete(text: &str, p: Position) -> Vec<CompletionItem> {
    let at = position_to_offset(text, p);
    let line_start = text[..at].rfind('\n').map(|k| k + 1).unwrap_or(0);
    let prefix = &text[line_start..at];
    let docs = key_docs();
    let detail = |k: &str| {
        docs.iter()
            .find(|(n, _)| n == k)
            .map(|(_, d)| format!("{} — {}", d.unit, d.meaning))
    };
    // `import "…`: the standard library.
    if prefix.trim_start().starts_with("import") && prefix.matches('"').count() == 1 {
        return silo_lang::loader::STDLIB
            .iter()
            .map(|(n, _)| item(n, CompletionItemKind::FILE, None))
            .collect();
    }
    let words: Vec<&str> = prefix.split_whitespace().collect();
    // `probe …`: the probe kinds.
    if words.first() == Some(&"probe") && words.len() <= 2 && !prefix.ends_with("  ") {
        return vocabulary::PROBES
            .iter()
            .map(|k| item(k, CompletionItemKind::ENUM_MEMBER, Some("probe".into())))
            .collect();
    }
    // After a number: the units.
    let before_word = prefix.trim_end_matches(|c: char| c.is_alphabetic());
    if before_word.ends_with(' ')
        && before_word
            .trim_end()
            .chars()
            .next_back()
            .is_some_and(|c| c.is_ascii_digit())
    {
        return vocabulary::UNITS
            .iter()
            .map(|u| item(u, CompletionItemKind::UNIT, None))
            .collect();
    }
    let ctx = context(text, at).unwrap_or_default();
    let head = ctx.first().map(String::as_str).unwrap_or("");
    if BLOCKS.contains(&head) {
        let pre = format!("{head}.");
        return vocabulary::keys()
            .filter_map(|(k, _)| k.strip_prefix(pre.as_str()).map(|s| (k, s)))
            .map(|(k, s)| item(s, CompletionItemKind::FIELD, detail(k)))
            .collect();
    }
    if head == "stage" {
        let name = ctx.get(1).map(String::as_str).unwrap_or("custom");
        let kind = ctx
            .get(2)
            .map(String::as_str)
            .filter(|k| vocabulary::STAGE_KINDS.contains(k))
            .unwrap_or(name);
        let mut v: Vec<CompletionItem> = vocabulary::stage_keys(kind)
            .iter()
            .map(|k| item(k, CompletionItemKind::FIELD, Some(format!("{kind} stage"))))
            .collect();
        for k in ["until", "check", "probe", "hook"] {
            v.push(item(k, CompletionItemKind::KEYWORD, None));
        }
        return v;
    }
    let mut v: Vec<CompletionItem> = vocabulary::keys()
        .map(|(k, _)| item(k, CompletionItemKind::FIELD, detail(k)))
        .collect();
    v.push(item("seed", CompletionItemKind::FIELD, detail("seed")));
    if head != "sweep" {
        for k in BLOCKS.iter().chain(&[
            "stage",
            "sweep",
            "let",
            "probe",
            "hook",
            "experiment",
            "import",
        ]) {
            v.push(item(k, CompletionItemKind::KEYWORD, None));
        }
    }
    v
}

/// The quick fixes of a diagnostic (as the server published it: the checker's help is in the
/// message after `help:`): (title, range, replacement, the diagnostic).
pub fn fixes(text: &str, d: &Diagnostic) -> Vec<(String, Range, String, Diagnostic)> {
    let mut out = Vec::new();
    let (a, b) = (
        position_to_offset(text, d.range.start),
        position_to_offset(text, d.range.end),
    );
    let Some(at) = text.get(a..b.max(a)) else {
        return out;
    };
    // "did you mean `X`?": X in place of the word the diagnostic points at (the last segment
    // of a path when X is a short name).
    if let Some(rest) = d.message.split("did you mean `").nth(1)
        && let Some(x) = rest.split('`').next()
        && !at.is_empty()
        && !at.contains(char::is_whitespace)
        && at != x
    {
        let (range, new) = match at.rfind('.') {
            Some(k) if !x.contains('.') => (
                Range {
                    start: offset_to_position(text, a + k + 1),
                    end: d.range.end,
                },
                x.to_string(),
            ),
            _ => (d.range, x.to_string()),
        };
        out.push((format!("replace `{at}` with `{x}`"), range, new, d.clone()));
    }
    // A grain count that is not whole: round, floor or ceil around the expression.
    if d.message.contains("write `round(…)`") && !at.is_empty() {
        for f in ["round", "floor", "ceil"] {
            out.push((
                format!("write `{f}({at})`"),
                d.range,
                format!("{f}({at})"),
                d.clone(),
            ));
        }
    }
    out
}

/// Experiments, their blocks, stages and sweeps.
pub fn symbols(text: &str) -> Vec<DocumentSymbol> {
    let Ok(file) = silo_lang::parse::parse(text, 0) else {
        return Vec::new();
    };
    let range = |s: silo_lang::Span| Range {
        start: offset_to_position(text, s.start),
        end: offset_to_position(text, s.end.max(s.start)),
    };
    #[allow(deprecated)]
    let sym = |name: String, kind: SymbolKind, r: Range, children| DocumentSymbol {
        name,
        detail: None,
        kind,
        tags: None,
        deprecated: None,
        range: r,
        selection_range: r,
        children,
    };
    let members = |ms: &[silo_lang::ast::Member]| -> Vec<DocumentSymbol> {
        use silo_lang::ast::Member;
        ms.iter()
            .filter_map(|m| match m {
                Member::Block(b) => {
                    Some(sym(b.name.clone(), SymbolKind::STRUCT, range(b.span), None))
                }
                Member::Stage(s) => Some(sym(
                    format!("stage {}", s.name),
                    SymbolKind::FUNCTION,
                    range(s.span),
                    None,
                )),
                Member::Sweep(s) => {
                    Some(sym("sweep".into(), SymbolKind::ARRAY, range(s.span), None))
                }
                _ => None,
            })
            .collect()
    };
    let mut out = members(&file.defaults);
    for e in &file.experiments {
        out.push(sym(
            e.name.clone(),
            SymbolKind::MODULE,
            range(e.span),
            Some(members(&e.members)),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_count_utf16_units() {
        let t = "a ± b\nµs x\n";
        for (off, line, col) in [(0, 0, 0), (2, 0, 2), (4, 0, 3), (7, 1, 0), (10, 1, 2)] {
            assert_eq!(
                offset_to_position(t, off),
                Position::new(line, col),
                "{off}"
            );
            assert_eq!(position_to_offset(t, Position::new(line, col)), off);
        }
        assert_eq!(position_to_offset(t, Position::new(9, 0)), t.len());
    }

    #[test]
    fn every_key_has_its_docs_row() {
        let docs = documented_keys();
        for (k, _) in vocabulary::keys() {
            assert!(
                docs.iter().any(|d| d == k),
                "docs/language.md's key table lacks `{k}`"
            );
        }
    }

    #[test]
    fn hover_completion_and_definition() {
        let t = "experiment e {\n  grains { friction = 0.6 }\n  let n = 4\n  stage lower { duration = n * 1 s }\n}\n";
        let h = hover(t, Position::new(1, 12)).unwrap();
        let HoverContents::Markup(m) = h.contents else {
            panic!()
        };
        assert!(
            m.value.contains("grains.friction") && m.value.contains("μ"),
            "{}",
            m.value
        );
        let c = complete(t, Position::new(1, 11));
        assert!(c.iter().any(|i| i.label == "count"), "{c:?}");
        let c = complete(t, Position::new(3, 16));
        assert!(c.iter().any(|i| i.label == "base_velocity"));
        let (_, r) = definition("/x/e.silo", t, Position::new(3, 27)).unwrap();
        assert_eq!(r.start, Position::new(2, 6));
        let s = symbols(t);
        assert_eq!(s[0].name, "e");
        assert_eq!(s[0].children.as_ref().unwrap().len(), 2);
    }

    #[test]
    fn quick_fixes_from_the_checkers_help() {
        let t = "grains { count = 20 cm / r; frction = 0.5 }\nsilo { width = 20 cms }\n";
        let d = |l, a, b, m: &str| Diagnostic {
            range: Range::new(Position::new(l, a), Position::new(l, b)),
            message: m.into(),
            ..Default::default()
        };
        let f = fixes(
            t,
            &d(
                1,
                18,
                21,
                "unknown unit `cms`\nhelp: did you mean `cm`? (units: …)",
            ),
        );
        assert_eq!((f[0].1.start.character, f[0].2.as_str()), (18, "cm"));
        let f = fixes(
            t,
            &d(0, 28, 35, "unknown key\nhelp: did you mean `friction`?"),
        );
        assert_eq!(f[0].2, "friction");
        let f = fixes(
            t,
            &d(
                0,
                17,
                26,
                "must be a whole number, not 3.5: write `round(…)`, …",
            ),
        );
        assert_eq!(f.len(), 3);
        assert_eq!(f[0].2, "round(20 cm / r)");
        assert!(fixes(t, &d(0, 0, 6, "no help here")).is_empty());
    }
}

/// The semantic token types the server uses, in legend order.
pub const TOKEN_TYPES: [SemanticTokenType; 9] = [
    SemanticTokenType::KEYWORD,
    SemanticTokenType::PROPERTY,
    SemanticTokenType::NUMBER,
    SemanticTokenType::STRING,
    SemanticTokenType::COMMENT,
    SemanticTokenType::OPERATOR,
    SemanticTokenType::VARIABLE,
    SemanticTokenType::FUNCTION,
    SemanticTokenType::TYPE,
];

const KEYWORDS: &[&str] = &[
    "import",
    "experiment",
    "stage",
    "sweep",
    "let",
    "probe",
    "hook",
    "until",
    "check",
    "every",
    "steps",
    "step",
    "on",
    "in",
    "rhai",
    "or",
    "and",
];

/// Semantic tokens of `text` (so that any LSP editor highlights `.silo` without a grammar):
/// keywords and block names, keys (a word before `=`), numbers, units (a word after a number),
/// strings, comments, operators, names and function calls; an embedded rhai block is left to
/// the editor. Encoded as LSP's relative 5-tuples (UTF-16 columns).
pub fn semantic_tokens(text: &str) -> Vec<SemanticToken> {
    // (offset, length in bytes, type)
    let mut toks: Vec<(usize, usize, u32)> = Vec::new();
    let b = text.as_bytes();
    let mut i = 0;
    let mut after_number = false;
    while i < b.len() {
        let c = text[i..].chars().next().unwrap_or(' ');
        let start = i;
        if c.is_whitespace() {
            i += c.len_utf8();
            continue;
        }
        let (len, ty) = if c == '#' || text[i..].starts_with("//") {
            (text[i..].find('\n').unwrap_or(text.len() - i), 4)
        } else if c == '"' {
            let end = text[i + 1..]
                .find(['"', '\n'])
                .map(|k| k + 2)
                .unwrap_or(text.len() - i);
            (end.min(text.len() - i), 3)
        } else if c.is_ascii_digit() {
            let mut k = i;
            while k < b.len()
                && (b[k].is_ascii_digit()
                    || (b[k] == b'.' && !text[k..].starts_with(".."))
                    || b[k] == b'e'
                    || b[k] == b'E'
                    || ((b[k] == b'-' || b[k] == b'+') && k > i && matches!(b[k - 1], b'e' | b'E')))
            {
                k += 1;
            }
            (k - i, 2)
        } else if is_word(c) && !text[i..].starts_with("..") {
            let mut k = i;
            while let Some(d) = text[k..].chars().next() {
                if !is_word(d) || text[k..].starts_with("..") {
                    break;
                }
                k += d.len_utf8();
            }
            let w = &text[i..k];
            let next = text[k..].trim_start();
            let ty = if KEYWORDS.contains(&w) || BLOCKS.contains(&w) {
                0
            } else if after_number && vocabulary::UNITS.contains(&w) {
                8
            } else if next.starts_with('(') {
                7
            } else if next.starts_with('=') && !next.starts_with("==") {
                1
            } else {
                6
            };
            (k - i, ty)
        } else {
            (c.len_utf8(), 5)
        };
        // `rhai {`: skip the block (its braces counted as the grammar counts them).
        if ty == 0 && &text[i..i + len] == "rhai" {
            toks.push((i, len, 0));
            let mut k = i + len;
            while k < b.len() && b[k].is_ascii_whitespace() {
                k += 1;
            }
            if b.get(k) == Some(&b'{') {
                k = silo_lang::fmt::rhai_block_end(text, k);
            }
            i = k;
            after_number = false;
            continue;
        }
        after_number = ty == 2;
        toks.push((start, len, ty));
        i = start + len.max(1);
    }
    let mut out = Vec::new();
    let mut prev = Position::new(0, 0);
    for (off, len, ty) in toks {
        let p = offset_to_position(text, off);
        let units: u32 = text[off..off + len]
            .chars()
            .map(|c| c.len_utf16() as u32)
            .sum();
        out.push(SemanticToken {
            delta_line: p.line - prev.line,
            delta_start: if p.line == prev.line {
                p.character - prev.character
            } else {
                p.character
            },
            length: units,
            token_type: ty,
            token_modifiers_bitset: 0,
        });
        prev = p;
    }
    out
}

#[cfg(test)]
mod semantic {
    use super::*;

    #[test]
    fn tokens_are_classified_and_relative() {
        let t = "silo { width = 20 cm } // L\nlet r = sqrt(4) * 1e-4 s\nhook h = rhai { let x = \"}\"; }\n";
        let got: Vec<(u32, u32, u32, u32)> = semantic_tokens(t)
            .iter()
            .map(|s| (s.delta_line, s.delta_start, s.length, s.token_type))
            .collect();
        assert_eq!(
            got,
            [
                (0, 0, 4, 0), // silo
                (0, 5, 1, 5), // {
                (0, 2, 5, 1), // width
                (0, 6, 1, 5), // =
                (0, 2, 2, 2), // 20
                (0, 3, 2, 8), // cm
                (0, 3, 1, 5), // }
                (0, 2, 4, 4), // // L
                (1, 0, 3, 0), // let
                (0, 4, 1, 1), // r
                (0, 2, 1, 5), // =
                (0, 2, 4, 7), // sqrt
                (0, 4, 1, 5), // (
                (0, 1, 1, 2), // 4
                (0, 1, 1, 5), // )
                (0, 2, 1, 5), // *
                (0, 2, 4, 2), // 1e-4
                (0, 5, 1, 8), // s
                (1, 0, 4, 0), // hook
                (0, 5, 1, 1), // h
                (0, 2, 1, 5), // =
                (0, 2, 4, 0), // rhai, its block skipped
            ]
        );
    }
}
