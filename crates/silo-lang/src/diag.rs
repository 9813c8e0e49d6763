//! Diagnostics as values: severity, stable code, span, message, help — and their renderings.

use serde::Serialize;

/// A byte range in one source file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub struct Span {
    /// Index of the file in the `Sources`.
    pub file: usize,
    /// Byte offset of the start.
    pub start: usize,
    /// Byte offset one past the end.
    pub end: usize,
}

impl Span {
    /// A span in `file`.
    pub fn new(file: usize, start: usize, end: usize) -> Span {
        Span { file, start, end }
    }
}

/// Severity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// Should be looked at; fails only with `--deny-warnings`.
    Warning,
    /// The file cannot run.
    Error,
}

/// One problem found in a source.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Diagnostic {
    /// Severity.
    pub severity: Severity,
    /// Stable code, e.g. `E0201`.
    pub code: &'static str,
    /// Lint name, e.g. `dimension-mismatch`.
    pub name: &'static str,
    /// What is wrong.
    pub message: String,
    /// Where.
    pub span: Span,
    /// How to fix it.
    pub help: Option<String>,
}

/// The source files of one check, by index.
#[derive(Debug, Clone, Default)]
pub struct Sources {
    /// (display name, text) per file.
    pub files: Vec<(String, String)>,
}

impl Sources {
    /// Adds a file and returns its index.
    pub fn add(&mut self, name: impl Into<String>, text: impl Into<String>) -> usize {
        self.files.push((name.into(), text.into()));
        self.files.len() - 1
    }

    /// 1-based (line, column) of a byte offset (column counted in characters).
    pub fn line_col(&self, file: usize, offset: usize) -> (usize, usize) {
        let text = &self.files[file].1;
        let offset = offset.min(text.len());
        let before = &text[..floor_char(text, offset)];
        let line = before.matches('\n').count() + 1;
        let col = before
            .rsplit('\n')
            .next()
            .map(|l| l.chars().count())
            .unwrap_or(0)
            + 1;
        (line, col)
    }

    /// Renders one diagnostic for a terminal: header, location, the source line, a caret line.
    pub fn render_human(&self, d: &Diagnostic) -> String {
        let (name, text) = &self.files[d.span.file];
        let (line, col) = self.line_col(d.span.file, d.span.start);
        let src = text.lines().nth(line - 1).unwrap_or("");
        let sev = match d.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        let (_, end_col) = self.line_col(d.span.file, d.span.end.max(d.span.start));
        let width = if self.line_col(d.span.file, d.span.end).0 == line {
            end_col.saturating_sub(col).max(1)
        } else {
            src.chars().count().saturating_sub(col - 1).max(1)
        };
        let gutter = line.to_string().len();
        let mut out = format!("{sev}[{}]: {} ({})\n", d.code, d.message, d.name);
        out += &format!("{:gutter$}--> {name}:{line}:{col}\n", "");
        out += &format!("{:gutter$} |\n", "");
        // A very long line is shown as a window of it around the span.
        const WINDOW: usize = 100;
        let chars: Vec<char> = src.chars().collect();
        let (from, shown, width) = if chars.len() > 2 * WINDOW {
            let from = (col - 1).saturating_sub(WINDOW / 2);
            let to = (from + WINDOW).min(chars.len());
            let text: String = chars[from..to].iter().collect();
            let lead = if from > 0 { "…" } else { "" };
            let tail = if to < chars.len() { "…" } else { "" };
            (
                from,
                format!("{lead}{text}{tail}"),
                width.min(to.saturating_sub(col - 1)).max(1),
            )
        } else {
            (0, src.to_string(), width)
        };
        let pad = col - 1 - from + usize::from(from > 0);
        out += &format!("{line} | {shown}\n");
        out += &format!(
            "{:gutter$} | {}{}\n",
            "",
            " ".repeat(pad),
            "^".repeat(width)
        );
        if let Some(h) = &d.help {
            out += &format!("{:gutter$} = help: {h}\n", "");
        }
        out
    }

    /// GitHub Actions annotation: `::error file=…,line=…,col=…,title=…::message`.
    pub fn render_github(&self, d: &Diagnostic) -> String {
        let (name, _) = &self.files[d.span.file];
        let (line, col) = self.line_col(d.span.file, d.span.start);
        let sev = match d.severity {
            Severity::Error => "error",
            Severity::Warning => "warning",
        };
        let msg = match &d.help {
            Some(h) => format!("{} (help: {h})", d.message),
            None => d.message.clone(),
        };
        format!(
            "::{sev} file={name},line={line},col={col},title={} {}::{}",
            d.code,
            d.name,
            msg.replace('\n', " ")
        )
    }

    /// Machine-readable form with file, line and column.
    pub fn to_json(&self, d: &Diagnostic) -> JsonDiagnostic {
        let (line, column) = self.line_col(d.span.file, d.span.start);
        let (end_line, end_column) = self.line_col(d.span.file, d.span.end);
        JsonDiagnostic {
            severity: d.severity,
            code: d.code,
            name: d.name,
            message: d.message.clone(),
            help: d.help.clone(),
            file: self.files[d.span.file].0.clone(),
            line,
            column,
            end_line,
            end_column,
        }
    }
}

fn floor_char(s: &str, mut i: usize) -> usize {
    while i > 0 && !s.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// A diagnostic as JSON (`silo check --format json`).
#[derive(Debug, Clone, Serialize)]
pub struct JsonDiagnostic {
    /// Severity.
    pub severity: Severity,
    /// Stable code.
    pub code: &'static str,
    /// Lint name.
    pub name: &'static str,
    /// Message.
    pub message: String,
    /// Help.
    pub help: Option<String>,
    /// File.
    pub file: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column (characters).
    pub column: usize,
    /// End line.
    pub end_line: usize,
    /// End column.
    pub end_column: usize,
}

/// Levenshtein distance, for "did you mean".
pub fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut cur = vec![i + 1; b.len() + 1];
        for (j, cb) in b.iter().enumerate() {
            cur[j + 1] = (prev[j] + (ca != *cb) as usize)
                .min(prev[j + 1] + 1)
                .min(cur[j] + 1);
        }
        prev = cur;
    }
    prev[b.len()]
}

/// The closest candidate within a small edit distance, as "did you mean `x`?".
pub fn did_you_mean<'a>(
    word: &str,
    candidates: impl IntoIterator<Item = &'a str>,
) -> Option<String> {
    candidates
        .into_iter()
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 3) && *d > 0)
        .min()
        .map(|(_, c)| format!("did you mean `{c}`?"))
}

/// A number for a message, to six significant digits with trailing zeros dropped (`3.6`, not
/// `3.5999999999999996`; `1.5e-7`; `12000`).
pub fn num(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    let trim = |s: String| {
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    };
    if (1e6..1e9).contains(&a) {
        let scale = 10f64.powi(a.log10().floor() as i32 - 5);
        format!("{:.0}", (v / scale).round() * scale)
    } else if (1e-4..1e6).contains(&a) {
        let digits = (5 - a.log10().floor() as i32).max(0) as usize;
        trim(format!("{v:.digits$}"))
    } else {
        let s = format!("{v:.5e}");
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{e}", trim(m.to_string())),
            None => s,
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn numbers_are_rounded_for_messages() {
        for (v, s) in [
            (3.5999999999999996, "3.6"),
            (0.1 + 0.2, "0.3"),
            (12000.0, "12000"),
            (6.666666666666667e-7, "6.66667e-7"),
            (-0.044271887242357, "-0.0442719"),
            (1e12, "1e12"),
            (123456789.0, "123457000"),
            (0.0, "0"),
        ] {
            assert_eq!(super::num(v), s, "{v}");
        }
    }
}
