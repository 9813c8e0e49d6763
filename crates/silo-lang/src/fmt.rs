//! `silo fmt`: the canonical layout of a `.silo` file.
//!
//! The formatter changes whitespace only, never a token: it lexes the file (strings, `//` and
//! `#` comments and embedded rhai blocks kept whole), and writes the tokens back with
//!
//! - two spaces of indentation per open `{` (a line starting with `}` one level less);
//! - one space where the source had any between two tokens on a line, none where it had none,
//!   and one on each side of `=`, before `{` and inside a one-line `{ … }`, none before `;`;
//! - the line breaks of the source, at most one blank line in a row, none at the start or
//!   end of the file or right inside a block's braces, no trailing whitespace, one final newline;
//! - alignment in runs of consecutive lines of one block (the stdlib's style): the `=` of
//!   assignments and `let`s, the `{` of one-line blocks (`silo   { … }`, `stage fill { … }`),
//!   and trailing comments (two spaces after the longest line of the run that has one);
//! - an embedded rhai block verbatim, shifted as a whole with its hook's indentation (not at
//!   all when it holds a backtick string, whose text a shift would change).
//!
//! A file that does not parse is refused (its error is the checker's). As a guarantee, the
//! output is lexed again and its tokens compared with the input's: a difference is an internal
//! error, never a changed file.

use crate::diag::Diagnostic;

/// Why a file cannot be formatted.
#[derive(Debug, Clone, PartialEq)]
pub enum FormatError {
    /// The file does not parse: the parser's diagnostic.
    Parse(Box<Diagnostic>),
    /// The formatter would have changed a token (a bug in the formatter: the file is left as
    /// it is).
    Internal(String),
}

impl std::fmt::Display for FormatError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FormatError::Parse(d) => write!(f, "{}", d.message),
            FormatError::Internal(m) => write!(
                f,
                "internal error: the formatter would change a token ({m}); the file is left as it is — please report it"
            ),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Word,
    Str,
    Comment,
    Rhai,
    Punct,
}

#[derive(Debug, Clone, PartialEq)]
struct Tok<'a> {
    kind: Kind,
    text: &'a str,
    /// Newlines in the whitespace before this token.
    breaks: usize,
    /// Whether whitespace preceded it (on the same line).
    space: bool,
    /// The column (in chars) its line started at in the source: its indentation there.
    line_indent: usize,
}

fn is_word(c: char) -> bool {
    c.is_alphanumeric() || c == '_' || c == '.'
}

/// The tokens of `src`. Rhai blocks (`rhai {` … the matching `}`) are one token.
fn lex(src: &str) -> Vec<Tok<'_>> {
    let b = src.as_bytes();
    let mut out: Vec<Tok> = Vec::new();
    let mut i = 0;
    let (mut breaks, mut space) = (0, false);
    let mut line_indent = 0;
    let mut at_line_start = true;
    let mut col = 0usize;
    while i < src.len() {
        let c = src[i..].chars().next().unwrap_or(' ');
        if c == '\n' {
            breaks += 1;
            space = false;
            at_line_start = true;
            col = 0;
            i += 1;
            continue;
        }
        if c.is_whitespace() {
            space = true;
            col += 1;
            i += c.len_utf8();
            continue;
        }
        if at_line_start {
            line_indent = col;
            at_line_start = false;
        }
        let start = i;
        let kind;
        if c == '"' {
            i += 1;
            while i < src.len() && b[i] != b'"' && b[i] != b'\n' {
                i += 1;
            }
            if i < src.len() && b[i] == b'"' {
                i += 1;
            }
            kind = Kind::Str;
        } else if c == '#' || src[i..].starts_with("//") {
            while i < src.len() && b[i] != b'\n' {
                i += 1;
            }
            kind = Kind::Comment;
        } else if c == '{'
            && out
                .last()
                .is_some_and(|t| t.kind == Kind::Word && t.text == "rhai")
        {
            i = rhai_block_end(src, i);
            kind = Kind::Rhai;
        } else if is_word(c) && !src[i..].starts_with("..") {
            while i < src.len() {
                let d = src[i..].chars().next().unwrap_or(' ');
                // `1..=3`: the range operator is not part of a word.
                if !is_word(d) || src[i..].starts_with("..") {
                    break;
                }
                i += d.len_utf8();
            }
            // A number's exponent sign: `1e-4`.
            if i < src.len()
                && (b[i] == b'-' || b[i] == b'+')
                && src[start..i].starts_with(|d: char| d.is_ascii_digit())
                && src[start..i].ends_with(['e', 'E'])
                && b.get(i + 1).is_some_and(|d| d.is_ascii_digit())
            {
                i += 1;
                while i < src.len() && b[i].is_ascii_digit() {
                    i += 1;
                }
            }
            kind = Kind::Word;
        } else {
            let ops = ["..=", "<=", ">=", "==", "!=", "+-"];
            let n = ops
                .iter()
                .find(|o| src[i..].starts_with(*o))
                .map(|o| o.len())
                .unwrap_or(c.len_utf8());
            i += n;
            kind = Kind::Punct;
        }
        let text = &src[start..i];
        col += text.chars().count();
        out.push(Tok {
            kind,
            text,
            breaks,
            space,
            line_indent,
        });
        if kind == Kind::Rhai {
            // The block may span lines: what follows it is on its last line.
            col = text
                .rsplit('\n')
                .next()
                .map(|l| l.chars().count())
                .unwrap_or(col);
        }
        breaks = 0;
        space = false;
    }
    out
}

/// The end (exclusive) of the rhai block opening at `i` (its `{`): braces in rhai comments,
/// strings and character literals do not count (as in the grammar's `rhai_body`). Also what
/// `silo lsp` skips when it colours a file.
pub fn rhai_block_end(src: &str, mut i: usize) -> usize {
    let b = src.as_bytes();
    let mut depth = 0usize;
    while i < b.len() {
        match b[i] {
            b'{' => depth += 1,
            b'}' => {
                depth -= 1;
                if depth == 0 {
                    return i + 1;
                }
            }
            b'/' if b.get(i + 1) == Some(&b'/') => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'/' if b.get(i + 1) == Some(&b'*') => {
                i += 2;
                while i + 1 < b.len() && !(b[i] == b'*' && b[i + 1] == b'/') {
                    i += 1;
                }
                i += 1;
            }
            q @ (b'"' | b'\'') => {
                i += 1;
                while i < b.len() && b[i] != q && b[i] != b'\n' {
                    if b[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
            }
            b'`' => {
                i += 1;
                while i < b.len() && b[i] != b'`' {
                    i += 1;
                }
            }
            _ => {}
        }
        i += 1;
    }
    b.len()
}

/// One output line before alignment.
#[derive(Debug, Default)]
struct Line<'a> {
    depth: usize,
    toks: Vec<Tok<'a>>,
    comment: Option<&'a str>,
    /// A blank line before it.
    blank_before: bool,
}

/// Formats `src` (a whole `.silo` file) to the canonical layout.
pub fn format(src: &str) -> Result<String, FormatError> {
    let src = crate::loader::normalize_line_ends(src);
    crate::parse::parse(&src, 0).map_err(|d| FormatError::Parse(Box::new(d)))?;
    let toks = lex(&src);
    // Lines, with the brace depth at their start.
    let mut lines: Vec<Line> = Vec::new();
    let mut depth = 0usize;
    for t in toks {
        let new_line = lines.is_empty() || t.breaks > 0;
        if new_line {
            let d = if t.kind == Kind::Punct && t.text == "}" {
                depth.saturating_sub(1)
            } else {
                depth
            };
            lines.push(Line {
                depth: d,
                blank_before: t.breaks > 1,
                ..Line::default()
            });
        }
        let line = lines.last_mut().expect("a line was pushed");
        match (t.kind, t.text) {
            (Kind::Comment, _) if !line.toks.is_empty() => line.comment = Some(t.text),
            (Kind::Punct, "{") => {
                depth += 1;
                line.toks.push(t);
            }
            (Kind::Punct, "}") => {
                depth = depth.saturating_sub(1);
                line.toks.push(t);
            }
            _ => line.toks.push(t),
        }
    }
    // No blank line at the start, right after a `{` or right before a `}`.
    for k in 0..lines.len() {
        let after_open = k > 0
            && lines[k - 1].comment.is_none()
            && lines[k - 1].toks.last().is_some_and(|t| t.text == "{");
        let before_close = lines[k].toks.first().is_some_and(|t| t.text == "}");
        if k == 0 || after_open || before_close {
            lines[k].blank_before = false;
        }
    }
    // Each line's code, with its alignment point (the byte offset where padding goes).
    let mut code: Vec<(String, Option<(Align, usize)>)> = lines.iter().map(render).collect();
    align_runs(&lines, &mut code);
    // Trailing comments: aligned in runs of consecutive commented code lines of one depth.
    let mut out = String::new();
    let mut k = 0;
    while k < lines.len() {
        let mut end = k + 1;
        if lines[k].comment.is_some() && !lines[k].toks.is_empty() {
            while end < lines.len()
                && lines[end].comment.is_some()
                && !lines[end].toks.is_empty()
                && !lines[end].blank_before
                && lines[end].depth == lines[k].depth
                && !multiline(&lines[end])
                && !multiline(&lines[end - 1])
            {
                end += 1;
            }
        }
        let width = (k..end)
            .map(|j| last_line_width(&code[j].0))
            .max()
            .unwrap_or(0);
        for j in k..end {
            let l = &lines[j];
            if l.blank_before {
                out.push('\n');
            }
            let indent = "  ".repeat(l.depth);
            let body = &code[j].0;
            let mut s = if l.toks.is_empty() {
                String::new()
            } else {
                format!("{indent}{body}")
            };
            if let Some(c) = l.comment {
                if l.toks.is_empty() {
                    s = format!("{indent}{}", c.trim_end());
                } else {
                    let pad = width + 2 - last_line_width(body);
                    s.push_str(&" ".repeat(pad));
                    s.push_str(c.trim_end());
                }
            }
            out.push_str(s.trim_end());
            out.push('\n');
        }
        k = end;
    }
    // The guarantee: the same tokens, in the same order.
    let (a, b) = (significant(&src), significant(&out));
    if a != b {
        let at = a
            .iter()
            .zip(&b)
            .position(|(x, y)| x != y)
            .unwrap_or(a.len().min(b.len()));
        return Err(FormatError::Internal(format!(
            "token {} `{}` became `{}`",
            at + 1,
            a.get(at).map(String::as_str).unwrap_or("end of file"),
            b.get(at).map(String::as_str).unwrap_or("end of file")
        )));
    }
    Ok(out)
}

/// Whether `src` is already in the canonical layout (`silo fmt --check`).
pub fn is_formatted(src: &str) -> Result<bool, FormatError> {
    Ok(format(src)? == src)
}

/// The tokens as text, rhai blocks with their lines' indentation and trailing spaces removed
/// (what a shift may change), comments with trailing spaces removed.
fn significant(src: &str) -> Vec<String> {
    lex(src)
        .into_iter()
        .map(|t| match t.kind {
            Kind::Rhai => t
                .text
                .lines()
                .map(|l| if t.text.contains('`') { l } else { l.trim() })
                .collect::<Vec<_>>()
                .join("\n"),
            Kind::Comment => t.text.trim_end().to_string(),
            _ => t.text.to_string(),
        })
        .collect()
}

fn multiline(l: &Line) -> bool {
    l.toks.iter().any(|t| t.text.contains('\n'))
}

fn last_line_width(s: &str) -> usize {
    s.rsplit('\n').next().unwrap_or("").chars().count()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Align {
    /// The `=` of `key = …` / `let name = …`.
    Eq,
    /// The `{` of a one-line block `silo { … }` / `stage fill { … }`.
    Brace,
}

const BLOCKS: [&str; 5] = ["silo", "grains", "contact", "integrator", "neighbor"];

/// A line's code with canonical spacing, and where it aligns.
fn render(l: &Line) -> (String, Option<(Align, usize)>) {
    let mut s = String::new();
    let mut align = None;
    let t = &l.toks;
    // Which token aligns: the first `=` after `path` or `let name`; the `{` after a block name
    // or `stage name` when the block closes on this line.
    let eq_at = match t.as_slice() {
        [a, e, ..] if a.kind == Kind::Word && e.text == "=" && a.text != "let" => Some(1),
        [l, _, e, ..] if l.text == "let" && e.text == "=" => Some(2),
        _ => None,
    };
    let one_line_block =
        t.last().is_some_and(|x| x.text == "}") && t.iter().filter(|x| x.text == "{").count() == 1;
    let brace_at = match t.as_slice() {
        [b, o, ..] if BLOCKS.contains(&b.text) && o.text == "{" && one_line_block => Some(1),
        [s, _, o, ..] if s.text == "stage" && o.text == "{" && one_line_block => Some(2),
        _ => None,
    };
    for (k, tok) in t.iter().enumerate() {
        let prev = k.checked_sub(1).map(|p| &t[p]);
        let spaced = match prev {
            None => false,
            Some(p) => {
                let around_eq = tok.text == "=" || p.text == "=";
                let brace =
                    tok.text == "{" || p.text == "{" || tok.text == "}" || tok.kind == Kind::Rhai;
                if tok.text == ";" || tok.text == "," {
                    false
                } else if around_eq || brace || p.text == ";" {
                    true
                } else {
                    tok.space
                }
            }
        };
        if spaced {
            s.push(' ');
        }
        if Some(k) == eq_at {
            align = Some((Align::Eq, s.len()));
        } else if Some(k) == brace_at {
            align = Some((Align::Brace, s.len()));
        }
        if tok.kind == Kind::Rhai {
            s.push_str(&shift_rhai(tok, l.depth));
        } else {
            s.push_str(tok.text);
        }
    }
    // The padding goes before the space that precedes the aligned token.
    let align = align.map(|(a, at)| (a, at.saturating_sub(1)));
    (s, align)
}

/// A rhai block's text with its lines after the first moved by the change in its hook line's
/// indentation (none when it holds a backtick string), trailing spaces removed.
fn shift_rhai(t: &Tok, depth: usize) -> String {
    if t.text.contains('`') {
        return t.text.to_string();
    }
    let new = 2 * depth;
    let old = t.line_indent;
    let mut lines = t.text.split('\n');
    let mut out = lines.next().unwrap_or("").trim_end().to_string();
    let rest: Vec<&str> = lines.collect();
    let removable = rest
        .iter()
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.len() - l.trim_start_matches(' ').len())
        .min()
        .unwrap_or(0);
    for l in rest {
        out.push('\n');
        let l = l.trim_end();
        if l.is_empty() {
            continue;
        }
        if new >= old {
            out.push_str(&" ".repeat(new - old));
            out.push_str(l);
        } else {
            out.push_str(&l[(old - new).min(removable)..]);
        }
    }
    out
}

/// Pads the alignment points of runs of consecutive lines (same depth, same kind, no blank or
/// comment-only line between) to one column.
fn align_runs(lines: &[Line], code: &mut [(String, Option<(Align, usize)>)]) {
    let mut k = 0;
    while k < lines.len() {
        let Some((kind, _)) = code[k].1 else {
            k += 1;
            continue;
        };
        let mut end = k + 1;
        while end < lines.len()
            && code[end].1.is_some_and(|(a, _)| a == kind)
            && lines[end].depth == lines[k].depth
            && !lines[end].blank_before
            && !multiline(&lines[end - 1])
        {
            end += 1;
        }
        let col = (k..end)
            .map(|j| {
                code[j].0[..code[j].1.map(|a| a.1).unwrap_or(0)]
                    .chars()
                    .count()
            })
            .max()
            .unwrap_or(0);
        for c in code.iter_mut().take(end).skip(k) {
            if let Some((_, at)) = c.1 {
                let have = c.0[..at].chars().count();
                c.0.insert_str(at, &" ".repeat(col - have));
            }
        }
        k = end;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f(s: &str) -> String {
        format(s).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn indents_spaces_and_aligns() {
        let src = "import \"std/paper2018.silo\"\nexperiment  demo{\n grains{count=300;friction = 0.6}\n      silo {width=20 cm}   // the box\n\n\n\n  let n=3\n  let spacing_x = 2 // cm\n}\n";
        let want = "import \"std/paper2018.silo\"\nexperiment demo {\n  grains { count = 300; friction = 0.6 }\n  silo   { width = 20 cm }  // the box\n\n  let n         = 3\n  let spacing_x = 2  // cm\n}\n";
        assert_eq!(f(src), want);
        assert_eq!(f(want), want, "a second pass changes nothing");
    }

    #[test]
    fn rhai_blocks_move_with_their_hook_and_keep_their_text() {
        let src = "experiment e {\nstage lower {\nhook h every 10 steps = rhai {\n  let x = 1;   \n    if x>0 { print(\"{\"); }\n}\n}\n}\n";
        let got = f(src);
        assert_eq!(
            got,
            "experiment e {\n  stage lower {\n    hook h every 10 steps = rhai {\n      let x = 1;\n        if x>0 { print(\"{\"); }\n    }\n  }\n}\n"
        );
        assert_eq!(f(&got), got);
        // A backtick string keeps its block verbatim.
        let raw = "experiment e {\n    hook h = rhai {\n let s = `a\n   b`;\n}\n}\n";
        assert!(f(raw).contains(" let s = `a\n   b`;\n}"), "{}", f(raw));
    }

    #[test]
    fn ranges_exponents_and_units_keep_their_tokens() {
        let src = "experiment e {\n  sweep { seed = 1..=3; grains.friction = [0.1,0.2] }\n  contact { t_coll = 1e-4 s }\n  dt = t_coll/150\n}\n";
        assert_eq!(f(src), src);
    }

    #[test]
    fn a_file_that_does_not_parse_is_refused() {
        assert!(matches!(
            format("experiment e { grains { count = } }"),
            Err(FormatError::Parse(_))
        ));
    }
}
