//! What the server reads from a document's text: positions (LSP counts UTF-16 code units),
//! the word and the block at the cursor, hover text, completions, definitions, symbols.

use lsp_types::*;
use silo_lang::check::vocabulary;
use silo_lang::units::Dim;
use silo_lang::{Checked, Lowered};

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

/// A number as a hover shows it: whole numbers whole, four significant digits otherwise,
/// scientific outside 1e-3 … 1e5 (`6.667e-7`, `-0.04429`, `80`).
fn num(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    if x == x.round() && x.abs() < 1e12 {
        return format!("{x:.0}");
    }
    let exp = x.abs().log10().floor() as i32;
    if (-3..5).contains(&exp) {
        let s = format!("{x:.*}", (3 - exp).max(0) as usize);
        let s = if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        };
        return s;
    }
    format!("{x:.3e}")
}

/// The lowered experiment the cursor is in (`blocks`: those open there, [`open_blocks`]): the
/// one whose `experiment NAME {` is open, else the file's only one.
fn experiment_at<'a>(blocks: &[Vec<String>], lowered: &'a [Lowered]) -> Option<&'a Lowered> {
    let named = blocks
        .iter()
        .find(|b| b.first().is_some_and(|w| w == "experiment"))
        .and_then(|b| b.get(1));
    match named {
        Some(n) => lowered.iter().find(|l| &l.name == n),
        None if lowered.len() == 1 => lowered.first(),
        None => None,
    }
}

/// The stage whose block is open among `blocks` (`stage NAME [: KIND] {`), by name.
fn stage_at(blocks: &[Vec<String>]) -> Option<String> {
    blocks
        .iter()
        .rev()
        .find(|b| b.first().is_some_and(|w| w == "stage"))
        .and_then(|b| b.get(1).cloned())
}

/// The dimension of a stage setting or `until` quantity, by its name in the source or in the
/// lowered plan (`kinetic_energy_below` is `until kinetic_energy < …`); None for others.
fn stage_dim(name: &str) -> Option<Dim> {
    Some(match name {
        "kinetic_energy" | "kinetic_energy_below" => Dim::ENERGY,
        "time" | "duration" | "max_time" => Dim::TIME,
        "base_velocity" | "speed" => Dim::VELOCITY,
        "distance" | "spacing" | "bin" => Dim::LENGTH,
        _ => return None,
    })
}

/// What `key` (a full key, or a stage setting inside `stage`) lowers to in each sweep point
/// (CGS, with its unit), as the hover's line: one value, or the values over the points.
fn lowered_line(ex: &Lowered, key: &str, stage: Option<&str>) -> Option<String> {
    let key = if key == "dt" && stage.is_none() {
        "integrator.dt"
    } else {
        key
    };
    let unit = match (stage, key) {
        (Some(_), "check_every") => Some("steps".to_string()),
        (Some(_), "spacing_factor") => Some("× max_diameter".to_string()),
        (Some(_), k) => stage_dim(k).map(|d| d.cgs_unit()),
        (None, _) => vocabulary::keys()
            .find(|(n, _)| *n == key)
            .map(|(_, d)| d.cgs_unit()),
    }
    .unwrap_or_default();
    let with_unit = |v: String| {
        if unit.is_empty() {
            v
        } else {
            format!("{v} {unit}")
        }
    };
    let mut values: Vec<String> = Vec::new();
    for plan in &ex.plans {
        let j = serde_json::to_value(plan).ok()?;
        let v = match (stage, key) {
            (Some(st), k) => {
                let s = j["stages"].as_array()?.iter().find(|s| s["name"] == st)?;
                s["kind"][k].as_f64().map(|x| with_unit(num(x)))
            }
            (None, "grains.radius") => Some(format!(
                "{} ± {} cm",
                num(j["grains"]["radius_mean"].as_f64()?),
                num(j["grains"]["radius_half_width"].as_f64()?)
            )),
            (None, k) => {
                let v = match k.split_once('.') {
                    Some((block, field)) => j.get(block).and_then(|b| b.get(field)),
                    None => j.get(k),
                }?;
                match v {
                    serde_json::Value::Number(n) => n.as_f64().map(|x| with_unit(num(x))),
                    serde_json::Value::String(s) => Some(s.clone()),
                    serde_json::Value::Null => Some("derived (not set)".into()),
                    _ => None,
                }
            }
        }?;
        if !values.contains(&v) {
            values.push(v);
        }
    }
    let n = ex.plans.len();
    match values.as_slice() {
        [] => None,
        [one] if n <= 1 => Some(format!("lowers to `{one}`")),
        [one] => Some(format!("lowers to `{one}` in all {n} sweep points")),
        many => Some(format!(
            "lowers to {} values over the {n} sweep points: `{}` … `{}`",
            many.len(),
            many[0],
            many[many.len() - 1]
        )),
    }
}

/// A probe's cadence in the stage at the cursor (or every stage that has it): steps and model
/// seconds, and how many samples the stage's steps give.
fn probe_line(ex: &Lowered, kind: &str, stage: Option<&str>) -> Option<String> {
    let plan = ex.plans.first()?;
    let dt = plan.integrator.dt;
    let j = serde_json::to_value(plan).ok()?;
    let mut lines = Vec::new();
    for (st, s) in j["stages"].as_array()?.iter().zip(&plan.stages) {
        if stage.is_some_and(|n| st["name"] != n) {
            continue;
        }
        for p in st["probes"].as_array()? {
            if p["kind"]["type"] != kind {
                continue;
            }
            let every = p["every"].as_f64()?;
            let steps = silo_lang::plan::priced_steps(s, dt);
            let samples = if steps > 0 {
                format!(", {} samples in its {} steps", steps / every as u64, steps)
            } else {
                String::new()
            };
            lines.push(format!(
                "in `{}`: every {} steps = {} s of model time (dt = {} s){samples}",
                st["name"].as_str().unwrap_or(""),
                num(every),
                num(every * dt),
                num(dt)
            ));
        }
    }
    (!lines.is_empty()).then(|| lines.join("\n\n"))
}

/// A sweep's size and `silo plan`'s price.
fn sweep_line(ex: &Lowered) -> String {
    let (steps, psteps) = silo_lang::plan::cost(&ex.plans);
    let n = ex.plans.len();
    format!(
        "**sweep** of `{}`: {n} point{}; at most {:.3e} particle-steps and {:.3e} steps (settle stages at their time limit); ≈ {} s on one GPU at the ensemble rate (`silo plan` gives the price per stage)",
        ex.name,
        if n == 1 { "" } else { "s" },
        psteps,
        steps as f64,
        num(silo_lang::plan::gpu_seconds(&ex.plans).round())
    )
}

fn markdown(value: String, range: Option<Range>) -> Hover {
    Hover {
        contents: HoverContents::Markup(MarkupContent {
            kind: MarkupKind::Markdown,
            value,
        }),
        range,
    }
}

/// Hover at `p`: a key's documentation and what it lowers to, a `let`'s definition and value,
/// a probe's cadence, a sweep's price, where an imported key was set (`checked`: the file as
/// checked now; while it has errors, or without it, only the documentation is shown).
pub fn hover(text: &str, p: Position, checked: Option<&Checked>) -> Option<Hover> {
    let lowered = checked.map_or(&[][..], |c| c.experiments.as_slice());
    let at = position_to_offset(text, p);
    let (word, s, e) = word_at(text, at)?;
    let range = Some(Range {
        start: offset_to_position(text, s),
        end: offset_to_position(text, e),
    });
    let blocks = open_blocks(text, at);
    let ex = experiment_at(&blocks, lowered);
    let stage = stage_at(&blocks);
    if word == "sweep"
        && let Some(ex) = ex
    {
        return Some(markdown(sweep_line(ex), range));
    }
    let ctx = blocks.last().cloned().unwrap_or_default();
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
            let vk = if k == "dt" {
                "integrator.dt"
            } else {
                k.as_str()
            };
            let dim = vocabulary::keys()
                .find(|(n, _)| *n == vk)
                .map(|(_, d)| format!(" — {}", d.cgs_unit()))
                .unwrap_or_default();
            let mut value = format!(
                "**`{k}`**{dim}\n\nunit: {} · default: {}\n\n{}",
                d.unit, d.default, d.meaning
            );
            if let Some(l) = ex.and_then(|ex| lowered_line(ex, k, None)) {
                value += &format!("\n\n{l}");
            }
            // Set in an imported file: which, and where.
            if let (Some(ex), Some(c)) = (ex, checked)
                && let Some((_, span)) = ex.keys.iter().find(|(n, _)| n == vk)
                && span.file != 0
                && let Some((name, src)) = c.sources.files.get(span.file)
            {
                let line = src[..span.start.min(src.len())].matches('\n').count() + 1;
                value += &format!("\n\nset in `{name}`, line {line}");
            }
            return Some(markdown(value, range));
        }
    }
    // A stage setting (`duration`, `base_velocity`, …) inside a stage: its lowered value.
    if let (Some(ex), Some(st)) = (ex, stage.as_deref())
        && ctx.first().is_some_and(|w| w == "stage")
        && let Some(l) = lowered_line(ex, word, Some(st))
    {
        return Some(markdown(
            format!("**`{word}`** of stage `{st}`\n\n{l}"),
            range,
        ));
    }
    // A `let` name: its definition line and its value.
    if let Some(def) = let_definition(text, word) {
        let line = text[def..].lines().next().unwrap_or("").trim();
        let mut value = format!("```silo\nlet {line}\n```");
        if let Some((_, v, u)) = ex.and_then(|ex| ex.lets.iter().find(|l| l.0 == word)) {
            let v = if u.is_empty() {
                num(*v)
            } else {
                format!("{} {u}", num(*v))
            };
            value += &format!("\n\n= `{v}` (CGS, at the first sweep point)");
        }
        return Some(markdown(value, range));
    }
    if vocabulary::PROBES.contains(&word) {
        let mut value = format!("probe **`{word}`** (docs/outputs.md lists its table)");
        if let Some(l) = ex.and_then(|ex| probe_line(ex, word, stage.as_deref())) {
            value += &format!("\n\n{l}");
        }
        return Some(markdown(value, range));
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

/// The byte ranges of the file's rhai blocks (`rhai { … }`), whose names are rhai's own.
fn rhai_spans(text: &str, code: &str) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(k) = code[from..].find("rhai") {
        let at = from + k;
        from = at + 4;
        let before = code[..at].chars().next_back().unwrap_or(' ');
        let rest = &code[at + 4..];
        let open = at + 4 + (rest.len() - rest.trim_start().len());
        if is_word(before) || code.as_bytes().get(open) != Some(&b'{') {
            continue;
        }
        let end = silo_lang::fmt::rhai_block_end(text, open);
        out.push((open, end));
        from = end.max(from);
    }
    out
}

/// References of the `let` name at `p`: every use of it in the file's silo code (not in
/// comments, strings, rhai blocks or as a segment of a dotted key), its `let` included when
/// `declaration` is set; empty when the word is not a `let` of this file.
pub fn references(text: &str, p: Position, declaration: bool) -> Vec<Range> {
    let at = position_to_offset(text, p);
    let Some((word, _, _)) = word_at(text, at) else {
        return Vec::new();
    };
    let Some(def) = let_definition(text, word) else {
        return Vec::new();
    };
    let code = code_before(text, text.len());
    let rhai = rhai_spans(text, &code);
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(k) = code[from..].find(word) {
        let s = from + k;
        let e = s + word.len();
        from = e;
        let before = code[..s].chars().next_back().unwrap_or(' ');
        let after = code[e..].chars().next().unwrap_or(' ');
        if is_word(before) || is_word(after) || before == '.' || after == '.' {
            continue;
        }
        if rhai.iter().any(|&(a, b)| s >= a && s < b) || (s == def && !declaration) {
            continue;
        }
        out.push(Range {
            start: offset_to_position(text, s),
            end: offset_to_position(text, e),
        });
    }
    out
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
    if words.first() == Some(&"probe")
        && (words.len() == 1 || (words.len() == 2 && !prefix.ends_with(' ')))
    {
        return vocabulary::PROBES
            .iter()
            .map(|k| item(k, CompletionItemKind::ENUM_MEMBER, Some("probe".into())))
            .collect();
    }
    let blocks = open_blocks(text, at);
    // Inside a hook's `rhai { … }`: the host API (silo_lang::plan::hook_api, the one list).
    if blocks.iter().any(|b| b.iter().any(|w| w == "rhai")) {
        let mut v: Vec<CompletionItem> = silo_lang::plan::hook_api::VARIABLES
            .iter()
            .map(|(n, u)| {
                let detail = if u.is_empty() {
                    "hook variable".to_string()
                } else {
                    format!("hook variable [{u}]")
                };
                item(n, CompletionItemKind::VARIABLE, Some(detail))
            })
            .collect();
        v.extend(
            silo_lang::plan::hook_api::FUNCTIONS
                .iter()
                .map(|(n, args)| {
                    item(
                        n,
                        CompletionItemKind::FUNCTION,
                        Some(format!("host function, {} argument(s)", args[0])),
                    )
                }),
        );
        return v;
    }
    let ctx = blocks.last().cloned().unwrap_or_default();
    let head = ctx.first().map(String::as_str).unwrap_or("");
    // After a number: the units, those of the dimension the key expects first.
    let before_word = prefix.trim_end_matches(|c: char| c.is_alphabetic());
    if before_word.ends_with(' ')
        && before_word
            .trim_end()
            .chars()
            .next_back()
            .is_some_and(|c| c.is_ascii_digit())
    {
        return units_for(expected_dim(prefix, &ctx));
    }
    // `stage NAME :` → the stage kinds; `hook ` → the hook points.
    if words.first() == Some(&"stage") && prefix.contains(':') && !prefix.contains('{') {
        return vocabulary::STAGE_KINDS
            .iter()
            .map(|k| {
                item(
                    k,
                    CompletionItemKind::ENUM_MEMBER,
                    Some("stage kind".into()),
                )
            })
            .collect();
    }
    if words.first() == Some(&"hook") && words.len() <= 2 && !prefix.ends_with("  ") {
        return vocabulary::HOOK_POINTS
            .iter()
            .map(|k| item(k, CompletionItemKind::EVENT, Some("hook point".into())))
            .collect();
    }
    // `probe KIND …` → its settings, `every`, `on`.
    if words.first() == Some(&"probe") && words.len() >= 2 {
        let kind = words[1];
        let mut v: Vec<CompletionItem> = vocabulary::probe_args(kind)
            .iter()
            .map(|k| {
                item(
                    k,
                    CompletionItemKind::FIELD,
                    Some(format!("{kind} setting")),
                )
            })
            .collect();
        for k in ["every", "on", "steps"] {
            v.push(item(k, CompletionItemKind::KEYWORD, None));
        }
        return v;
    }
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

/// The dimension the value being typed on this line should have: the key before its `=`
/// (in its block or stage), or the name before `<`/`>` in an `until`; None when unknown.
fn expected_dim(prefix: &str, ctx: &[String]) -> Option<Dim> {
    let code = prefix.rsplit(['{', ';']).next().unwrap_or(prefix);
    let (lhs, op) = if let Some(k) = code.rfind(['<', '>']) {
        (&code[..k], '<')
    } else {
        let k = code.find('=')?;
        (&code[..k], '=')
    };
    let name = lhs
        .trim_end_matches(['<', '>', '='])
        .split_whitespace()
        .next_back()?;
    let head = ctx.first().map(String::as_str).unwrap_or("");
    if op == '<' || head == "stage" {
        return stage_dim(name);
    }
    let full = if BLOCKS.contains(&head) && !name.contains('.') {
        format!("{head}.{name}")
    } else if name == "dt" {
        "integrator.dt".to_string()
    } else {
        name.to_string()
    };
    let full = full.strip_suffix(".mean").unwrap_or(&full).to_string();
    vocabulary::keys().find(|(k, _)| *k == full).map(|(_, d)| d)
}

/// Unit completions: with an expected dimension, the unit expressions of it (`cm/s` for a
/// velocity, the CGS one first); without, every unit name.
fn units_for(dim: Option<Dim>) -> Vec<CompletionItem> {
    let Some(dim) = dim.filter(|d| *d != Dim::ONE) else {
        return vocabulary::UNITS
            .iter()
            .map(|u| item(u, CompletionItemKind::UNIT, None))
            .collect();
    };
    let dim_of = |f: &[(&str, i32)]| {
        let f: Vec<(String, i32)> = f.iter().map(|(n, e)| (n.to_string(), *e)).collect();
        silo_lang::units::quantity(1.0, &f).map(|q| q.dim)
    };
    let mut names: Vec<String> = Vec::new();
    for a in vocabulary::UNITS {
        if dim_of(&[(a, 1)]) == Some(dim) {
            names.push(a.to_string());
        }
        for b in ["s", "ms", "us", "mm", "cm", "m"] {
            for (e, sfx) in [(1, ""), (2, "^2")] {
                if a != &b && dim_of(&[(a, 1), (b, -e)]) == Some(dim) {
                    names.push(format!("{a}/{b}{sfx}"));
                }
            }
        }
    }
    let cgs = dim.cgs_unit();
    names.sort_by_key(|n| (n != &cgs, n.len()));
    names.dedup();
    names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            let mut it = item(
                n,
                CompletionItemKind::UNIT,
                Some(format!("{cgs}-dimension unit")),
            );
            it.sort_text = Some(format!("{i:03}"));
            it
        })
        .collect()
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
        let h = hover(t, Position::new(1, 12), None).unwrap();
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

    /// With the file checked, a hover adds what it lowers to: a key's CGS value (one, or the
    /// range over the sweep), a `let`'s value, a stage setting's value, a probe's cadence in
    /// steps and model seconds with its sample count, a sweep's size and price.
    #[test]
    fn hover_shows_what_the_file_lowers_to() {
        let t = "import \"std/paper2018.silo\"\nexperiment e {\n  grains { count = 400 }\n  let n = 100\n  stage lower {\n    duration = 0.5 s\n    base_velocity = -0.01 cm/s\n    probe wall_forces every n steps\n  }\n  sweep { silo.width = [20 cm, 40 cm]; seed = 1..=3 }\n}\n";
        let checked = silo_lang::check_source("e.silo", t, &silo_lang::MemLoader::default());
        assert!(!checked.has_errors(), "{:?}", checked.diagnostics);
        let h = |l: u32, c: u32| -> String {
            let h = hover(t, Position::new(l, c), Some(&checked)).unwrap();
            let HoverContents::Markup(m) = h.contents else {
                panic!()
            };
            m.value
        };
        let count = h(2, 12);
        assert!(
            count.contains("lowers to `400` in all 6 sweep points"),
            "{count}"
        );
        let n = h(3, 6);
        assert!(n.contains("let n = 100") && n.contains("= `100`"), "{n}");
        let d = h(5, 6);
        assert!(d.contains("lowers to `0.5 s`"), "{d}");
        // dt = 1e-4 s / 150: 100 steps = 6.667e-5 s; 0.5 s = 750 000 steps → 7 500 samples.
        let p = h(7, 12);
        assert!(
            p.contains("every 100 steps = 6.667e-5 s")
                && p.contains("7500 samples in its 750000 steps"),
            "{p}"
        );
        let sw = h(9, 3);
        assert!(sw.contains("6 points"), "{sw}");
        // A key the sweep varies reads as its range.
        let w = h(9, 13);
        assert!(
            w.contains("2 values over the 6 sweep points: `20 cm` … `40 cm`"),
            "{w}"
        );
        // The issue's own example: `dt = t_coll / 150` → 6.667e-7 s.
        let t2 = "import \"std/paper2018.silo\"\nexperiment e {\n  dt = t_coll / 150\n  grains { count = 10 }\n}\n";
        let c2 = silo_lang::check_source("e.silo", t2, &silo_lang::MemLoader::default());
        let h2 = hover(t2, Position::new(2, 3), Some(&c2)).unwrap();
        let HoverContents::Markup(m2) = h2.contents else {
            panic!()
        };
        assert!(m2.value.contains("lowers to `6.667e-7 s`"), "{}", m2.value);
        assert!(
            !m2.value.contains("set in"),
            "set here, not imported: {}",
            m2.value
        );
        // A key set only in an imported file: which file, which line.
        let lib = "import \"std/paper2018.silo\"\n\nsilo { width = 30 cm }\n";
        let main = "import \"lib.silo\"\nexperiment e {\n  let w = silo.width\n  grains { count = w / 1 cm }\n}\n";
        let c3 = silo_lang::check_source(
            "main.silo",
            main,
            &silo_lang::MemLoader::new(&[("lib.silo", lib)]),
        );
        assert!(!c3.has_errors(), "{:?}", c3.diagnostics);
        let h3 = hover(main, Position::new(2, 12), Some(&c3)).unwrap();
        let HoverContents::Markup(m3) = h3.contents else {
            panic!()
        };
        assert!(
            m3.value.contains("lowers to `30 cm`")
                && m3.value.contains("set in `lib.silo`, line 3"),
            "{}",
            m3.value
        );
        // Without a checked file, the documentation alone.
        let bare = hover(t, Position::new(2, 12), None).unwrap();
        let HoverContents::Markup(m) = bare.contents else {
            panic!()
        };
        assert!(!m.value.contains("lowers to"), "{}", m.value);
    }

    /// References of a `let`: its uses in silo code, with or without the `let` itself; not in
    /// comments, strings, rhai blocks, other names or dotted keys.
    #[test]
    fn references_of_a_let() {
        let t = "experiment e {\n  let n = 4 // n here is a comment\n  let nn = n * 2\n  grains { count = n * 100 }\n  hook on_sample = rhai { let n = 1; log(\"n\"); }\n  stage lower { duration = n * 1 s; x.n = 1 }\n}\n";
        let refs = references(t, Position::new(3, 19), true);
        let lines: Vec<(u32, u32)> = refs
            .iter()
            .map(|r| (r.start.line, r.start.character))
            .collect();
        assert_eq!(lines, vec![(1, 6), (2, 11), (3, 19), (5, 27)], "{refs:?}");
        let without = references(t, Position::new(1, 6), false);
        assert_eq!(without.len(), 3, "{without:?}");
        // Not a `let`: nothing.
        assert!(references(t, Position::new(3, 5), true).is_empty());
    }

    /// Completion by place: the host API inside a hook's rhai, stage kinds after `stage NAME :`,
    /// hook points after `hook`, a probe's settings after its kind, units of the dimension the
    /// key expects (CGS first), every unit where none is known.
    #[test]
    fn completion_by_place() {
        let labels = |t: &str, l: u32, c: u32| -> Vec<String> {
            complete(t, Position::new(l, c))
                .into_iter()
                .map(|i| i.label)
                .collect()
        };
        let t = "experiment e {\n  hook on_sample = rhai { if base_normal > 1.0 {  } }\n  stage go:  \n}\n";
        let r = labels(t, 1, 47);
        assert!(
            r.contains(&"base_normal".to_string()) && r.contains(&"end_stage".to_string()),
            "{r:?}"
        );
        assert!(!r.contains(&"grains.count".to_string()), "{r:?}");
        let k = labels(t, 2, 11);
        assert_eq!(k, vec!["fill", "settle", "lower", "custom"]);
        let h = labels("hook ", 0, 5);
        assert!(h.contains(&"on_sample".to_string()), "{h:?}");
        let p = labels("stage lower {\n  probe wall_profile ", 1, 21);
        assert!(
            p.contains(&"bin".to_string()) && p.contains(&"every".to_string()),
            "{p:?}"
        );
        let v = labels("stage lower {\n  base_velocity = -0.01 ", 1, 24);
        assert_eq!(v.first().map(String::as_str), Some("cm/s"), "{v:?}");
        assert!(
            v.contains(&"mm/s".to_string()) && !v.contains(&"cm".to_string()),
            "{v:?}"
        );
        let d = labels("grains { density = 4 ", 0, 21);
        assert_eq!(d.first().map(String::as_str), Some("g/cm^2"), "{d:?}");
        let w = labels("silo { width = 20 ", 0, 18);
        assert_eq!(w.first().map(String::as_str), Some("cm"), "{w:?}");
        assert!(
            w.contains(&"mm".to_string()) && !w.contains(&"s".to_string()),
            "{w:?}"
        );
        let e = labels("stage s { until kinetic_energy < 1e-6 ", 0, 38);
        assert!(
            e.contains(&"erg".to_string()) && e.contains(&"J".to_string()),
            "{e:?}"
        );
        let any = labels("let x = 3 ", 0, 10);
        assert!(
            any.contains(&"s".to_string()) && any.contains(&"cm".to_string()),
            "{any:?}"
        );
    }

    /// A file mid-edit never breaks a request: every example, standard-library file and checker
    /// fixture, cut at many places (as while typing), is checked, and hover, completion,
    /// definition, references, symbols, semantic tokens and the quick fixes of its diagnostics
    /// are asked at many cursor positions; none may panic.
    #[test]
    fn requests_survive_files_cut_anywhere() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut files = Vec::new();
        for dir in [
            "examples",
            "examples/paper",
            "stdlib",
            "tests/check/fixtures",
        ] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().is_some_and(|x| x == "silo") {
                    files.push(std::fs::read_to_string(&p).unwrap());
                }
            }
        }
        assert!(files.len() > 40, "{}", files.len());
        let mut asked = 0usize;
        for full in &files {
            let cuts: Vec<usize> = (0..=full.len())
                .step_by(41)
                .chain([full.len()])
                .filter(|&k| full.is_char_boundary(k))
                .collect();
            for cut in cuts {
                let t = &full[..cut];
                let checked =
                    silo_lang::check_source("cut.silo", t, &silo_lang::MemLoader::default());
                let lines = t.lines().count() as u32 + 1;
                for l in (0..lines).step_by(3) {
                    for c in [0u32, 2, 5, 9, 14, 22, 40] {
                        let p = Position::new(l, c);
                        let _ = hover(t, p, Some(&checked));
                        let _ = complete(t, p);
                        let _ = definition("/x/cut.silo", t, p);
                        let _ = references(t, p, true);
                        asked += 1;
                    }
                }
                let _ = symbols(t);
                let _ = semantic_tokens(t);
                for d in &checked.diagnostics {
                    let (n, sources) = (d.span.file, &checked.sources);
                    if n != 0 || sources.files.is_empty() {
                        continue;
                    }
                    let start = offset_to_position(t, d.span.start.min(t.len()));
                    let end = offset_to_position(t, d.span.end.min(t.len()));
                    let lsp = Diagnostic {
                        range: Range::new(start, end),
                        message: format!(
                            "{}{}",
                            d.message,
                            d.help
                                .as_deref()
                                .map(|h| format!("\nhelp: {h}"))
                                .unwrap_or_default()
                        ),
                        ..Default::default()
                    };
                    let _ = fixes(t, &lsp);
                }
            }
        }
        assert!(asked > 10_000, "{asked}");
    }

    #[test]
    fn num_prints_like_a_physicist() {
        assert_eq!(num(80.0), "80");
        assert_eq!(num(6.666666666666667e-7), "6.667e-7");
        assert_eq!(num(-0.04429446918070021), "-0.04429");
        assert_eq!(num(0.6), "0.6");
        assert_eq!(num(12345.678), "12346");
        assert_eq!(num(123456.7), "1.235e5");
        assert_eq!(num(3.25), "3.25");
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
