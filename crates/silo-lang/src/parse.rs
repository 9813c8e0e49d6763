//! Parsing: pest pairs → the AST, with spans. Syntax errors become diagnostics (E0001).

use crate::ast::*;
use crate::diag::{Diagnostic, Severity, Span};
use crate::lints;
use pest::Parser;
use pest::iterators::Pair;

#[allow(missing_docs)]
mod grammar {
    #[derive(pest_derive::Parser)]
    #[grammar = "silo.pest"]
    pub struct SiloParser;
}
use grammar::{Rule, SiloParser};

/// Deepest bracket nesting accepted.
const MAX_NESTING: usize = 128;
/// Most operators in one value (between `=`, `;`, `{` or `}`): the expression tree is built
/// and evaluated recursively, one level per operator.
const MAX_OPERATORS: usize = 4096;

/// Refuses, before the recursive parts of parsing and evaluation could exhaust the stack,
/// brackets nested deeper than [`MAX_NESTING`] and values with more than [`MAX_OPERATORS`]
/// operators. Comments and strings are skipped (their brackets do not count).
fn prescan(text: &str, file: usize) -> Result<(), Diagnostic> {
    let refuse = |i: usize, msg: String| {
        Err(lints::diag(
            lints::SYNTAX,
            Span::new(file, i, i + 1),
            msg,
            Some("simplify the expression".into()),
        ))
    };
    let (mut depth, mut ops) = (0usize, 0usize);
    let mut chars = text.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        match c {
            '/' if chars.peek().is_some_and(|(_, n)| *n == '/') => {
                while chars.next_if(|(_, n)| *n != '\n').is_some() {}
            }
            '#' => while chars.next_if(|(_, n)| *n != '\n').is_some() {},
            '"' => while chars.next_if(|(_, n)| *n != '"' && *n != '\n').is_some() {},
            '(' | '[' | '{' => depth += 1,
            ')' | ']' | '}' => depth = depth.saturating_sub(1),
            '+' | '-' | '*' | '/' | '^' => ops += 1,
            _ => {}
        }
        if matches!(c, '=' | ';' | '{' | '}') {
            ops = 0;
        }
        if depth > MAX_NESTING {
            return refuse(i, format!("nesting deeper than {MAX_NESTING} levels"));
        }
        if ops > MAX_OPERATORS {
            return refuse(
                i,
                format!("a value with more than {MAX_OPERATORS} operators"),
            );
        }
    }
    Ok(())
}

/// Parses `text` (file index `file`). On a syntax error returns one diagnostic.
pub fn parse(text: &str, file: usize) -> Result<File, Diagnostic> {
    prescan(text, file)?;
    let pairs = SiloParser::parse(Rule::file, text).map_err(|e| syntax_error(e, file, text))?;
    let mut out = File::default();
    let b = Builder { file };
    for pair in pairs
        .into_iter()
        .next()
        .map(|p| p.into_inner())
        .into_iter()
        .flatten()
    {
        match pair.as_rule() {
            Rule::import => {
                let s = pair
                    .into_inner()
                    .find(|p| p.as_rule() == Rule::string)
                    .expect("grammar: import has a string");
                let inner = s
                    .clone()
                    .into_inner()
                    .next()
                    .map(|p| p.as_str().to_string())
                    .unwrap_or_default();
                out.imports.push(Import {
                    path: inner,
                    span: b.span(&s),
                });
            }
            Rule::experiment => {
                let mut it = pair.into_inner().filter(|p| {
                    !matches!(
                        p.as_rule(),
                        Rule::lbrace | Rule::rbrace | Rule::k_experiment
                    )
                });
                let name = it.next().expect("grammar: experiment has a name");
                let members = it.filter_map(|p| b.member(p)).collect();
                out.experiments.push(Experiment {
                    name: name.as_str().to_string(),
                    span: b.span(&name),
                    members,
                });
            }
            Rule::EOI => {}
            _ => {
                if let Some(m) = b.member(pair) {
                    out.defaults.push(m);
                }
            }
        }
    }
    Ok(out)
}

/// Unit names the grammar knows (`unit_name` in silo.pest).
const UNIT_NAMES: &[&str] = &[
    "cm", "mm", "m", "g", "kg", "s", "ms", "us", "µs", "dyn", "N", "erg", "J", "rad",
];
/// Spellings of units seen in the wild, and the unit meant.
const UNIT_ALIASES: &[(&str, &str)] = &[
    ("sec", "s"),
    ("secs", "s"),
    ("second", "s"),
    ("seconds", "s"),
    ("msec", "ms"),
    ("meter", "m"),
    ("meters", "m"),
    ("metre", "m"),
    ("metres", "m"),
    ("cms", "cm"),
    ("gram", "g"),
    ("grams", "g"),
    ("gr", "g"),
    ("newton", "N"),
    ("joule", "J"),
    ("dyne", "dyn"),
    ("dynes", "dyn"),
    ("ergs", "erg"),
];
/// Block names the grammar knows (`block_name` in silo.pest).
pub(crate) const BLOCK_NAMES: &[&str] = &["silo", "grains", "contact", "integrator", "neighbor"];

/// The identifier that ends `text[..at]` (spaces skipped), its start, and the character
/// before it (spaces skipped).
fn word_before(text: &str, at: usize) -> Option<(&str, usize, Option<char>)> {
    let head = text[..at.min(text.len())].trim_end();
    let start = head
        .char_indices()
        .rev()
        .take_while(|(_, c)| c.is_alphanumeric() || *c == '_' || *c == 'µ')
        .last()
        .map(|(i, _)| i)?;
    let word = &head[start..];
    let prev = head[..start]
        .trim_end_matches([' ', '\t'])
        .chars()
        .next_back();
    (!word.is_empty()).then_some((word, start, prev))
}

/// A misspelt unit after a number (`20 cms`) or a misspelt block name before `{`
/// (`grain { … }`): the grammar sees a new key there and expects `=`; say what it is.
fn likely_mistake(text: &str, file: usize, at: usize) -> Option<Diagnostic> {
    let (word, wstart, prev) = word_before(text, at)?;
    let span = Span::new(file, wstart, wstart + word.len());
    let next = text[at.min(text.len())..].chars().next();
    if prev.is_some_and(|c| c.is_ascii_digit() || c == '.')
        && !word.chars().next().is_some_and(|c| c.is_ascii_digit())
    {
        return Some(lints::diag(
            lints::UNKNOWN_NAME,
            span,
            format!("unknown unit `{word}`"),
            Some(
                UNIT_ALIASES
                    .iter()
                    .find(|(a, _)| a.eq_ignore_ascii_case(word))
                    .map(|(_, u)| format!("did you mean `{u}`?"))
                    .or_else(|| crate::diag::did_you_mean(word, UNIT_NAMES.iter().copied()))
                    .map(|h| format!("{h} (units: {})", UNIT_NAMES.join(", ")))
                    .unwrap_or_else(|| format!("units are {}", UNIT_NAMES.join(", "))),
            ),
        ));
    }
    if next == Some('{')
        && prev.is_none_or(|c| matches!(c, '{' | '}' | ';' | '\n'))
        && let Some(help) = crate::diag::did_you_mean(word, BLOCK_NAMES.iter().copied())
    {
        return Some(lints::diag(
            lints::UNKNOWN_NAME,
            span,
            format!("unknown block `{word}`"),
            Some(format!(
                "{help} (blocks: {}; stages are `stage NAME {{ … }}`)",
                BLOCK_NAMES.join(", ")
            )),
        ));
    }
    None
}

fn syntax_error(e: pest::error::Error<Rule>, file: usize, text: &str) -> Diagnostic {
    use pest::error::{ErrorVariant, InputLocation};
    let (start, end) = match e.location {
        InputLocation::Pos(p) => (p, next_char(text, p)),
        InputLocation::Span((s, e)) => (s, e),
    };
    if let Some(d) = odd_char(text, file, start).or_else(|| likely_mistake(text, file, start)) {
        return d;
    }
    if start >= text.trim_end().len()
        && let Some(d) = unclosed_brace(text, file)
    {
        return d;
    }
    let message = match &e.variant {
        ErrorVariant::ParsingError { positives, .. } => {
            let mut names: Vec<String> = positives.iter().map(|r| rule_name(*r)).collect();
            names.sort();
            names.dedup();
            if names.is_empty() {
                "unexpected input".to_string()
            } else {
                format!("expected {}", names.join(", "))
            }
        }
        ErrorVariant::CustomError { message } => message.clone(),
    };
    let found = text[start.min(text.len())..]
        .chars()
        .next()
        .map(|c| format!(", found `{c}`"))
        .unwrap_or_else(|| ", found the end of the file".into());
    lints::diag(
        lints::SYNTAX,
        Span::new(file, start, end),
        format!("{message}{found}"),
        Some("check the statement just before this point".into()),
    )
}

fn next_char(text: &str, p: usize) -> usize {
    text[p.min(text.len())..]
        .chars()
        .next()
        .map(|c| p + c.len_utf8())
        .unwrap_or(p)
}

fn rule_name(r: Rule) -> String {
    match r {
        Rule::semi => "`;`".into(),
        Rule::lbrace => "`{`".into(),
        Rule::rbrace => "`}`".into(),
        Rule::eq => "`=`".into(),
        Rule::expr
        | Rule::term
        | Rule::factor
        | Rule::unary
        | Rule::quantity
        | Rule::number
        | Rule::value => "a value".into(),
        Rule::path | Rule::ident => "a name".into(),
        Rule::string => "a string".into(),
        Rule::unit | Rule::unit_name | Rule::unit_pow => "a unit".into(),
        Rule::experiment | Rule::k_experiment => "`experiment`".into(),
        Rule::import | Rule::k_import => "`import`".into(),
        Rule::block | Rule::block_name => {
            "a block (silo, grains, contact, integrator, neighbor)".into()
        }
        Rule::stage | Rule::k_stage => "`stage`".into(),
        Rule::sweep | Rule::k_sweep => "`sweep`".into(),
        Rule::hook | Rule::k_hook => "`hook`".into(),
        Rule::probe | Rule::k_probe => "`probe`".into(),
        Rule::let_stmt | Rule::k_let => "`let`".into(),
        Rule::assign => "an assignment `name = value`".into(),
        Rule::until | Rule::k_until => "`until`".into(),
        Rule::check | Rule::k_check => "`check every N steps`".into(),
        Rule::cmp_op => "a comparison (<, <=, >, >=)".into(),
        Rule::range | Rule::list => "a range `a..=b` or a list `[a, b]`".into(),
        Rule::EOI => "the end of the file".into(),
        other => format!("{other:?}"),
    }
}

struct Builder {
    file: usize,
}

impl Builder {
    /// The span of `p` without the whitespace pest lets a compound rule end with, so a
    /// caret covers the value (`20 s`) and not the space after it.
    fn span(&self, p: &Pair<Rule>) -> Span {
        let s = p.as_span();
        let trailing = s.as_str().len() - s.as_str().trim_end().len();
        Span::new(self.file, s.start(), (s.end() - trailing).max(s.start()))
    }

    fn member(&self, p: Pair<Rule>) -> Option<Member> {
        Some(match p.as_rule() {
            Rule::block => {
                let mut it = p.into_inner();
                let name = it.next()?;
                let assigns = it
                    .filter(|q| q.as_rule() == Rule::assign)
                    .map(|q| self.assign(q))
                    .collect();
                Member::Block(Block {
                    name: name.as_str().to_string(),
                    span: self.span(&name),
                    assigns,
                })
            }
            Rule::let_stmt => Member::Let(self.assign(p)),
            Rule::assign => Member::Assign(self.assign(p)),
            Rule::stage => Member::Stage(self.stage(p)),
            Rule::sweep => Member::Sweep(self.sweep(p)),
            Rule::hook => Member::Hook(self.hook(p)),
            Rule::probe => Member::Probe(self.probe(p)),
            _ => return None,
        })
    }

    fn assign(&self, p: Pair<Rule>) -> Assign {
        let mut key = None;
        let mut value = None;
        for q in p.into_inner() {
            match q.as_rule() {
                Rule::path | Rule::ident if key.is_none() => {
                    key = Some((q.as_str().to_string(), self.span(&q)))
                }
                Rule::value => value = Some(self.value(q)),
                _ => {}
            }
        }
        let (key, key_span) = key.expect("grammar: assignment has a key");
        Assign {
            key,
            key_span,
            value: value.expect("grammar: assignment has a value"),
        }
    }

    fn value(&self, p: Pair<Rule>) -> Value {
        let span = self.span(&p);
        let mut exprs = p.into_inner().filter(|q| q.as_rule() == Rule::expr);
        let expr = self.expr(exprs.next().expect("grammar: value has an expression"));
        let pm = exprs.next().map(|e| self.expr(e));
        Value { expr, pm, span }
    }

    fn stage(&self, p: Pair<Rule>) -> Stage {
        let mut it = p
            .into_inner()
            .filter(|q| !matches!(q.as_rule(), Rule::lbrace | Rule::rbrace | Rule::k_stage));
        let name = it.next().expect("grammar: stage has a name");
        let mut st = Stage {
            name: name.as_str().to_string(),
            span: self.span(&name),
            kind: None,
            assigns: vec![],
            until: None,
            check: vec![],
            probes: vec![],
            hooks: vec![],
        };
        for q in it {
            match q.as_rule() {
                Rule::ident => st.kind = Some((q.as_str().to_string(), self.span(&q))),
                Rule::assign => st.assigns.push(self.assign(q)),
                Rule::until => {
                    let c = q
                        .into_inner()
                        .find(|r| r.as_rule() == Rule::condition)
                        .expect("grammar: until has a condition");
                    st.until = Some(self.condition(c));
                }
                Rule::check => st.check.extend(
                    q.into_inner()
                        .filter(|r| r.as_rule() == Rule::every)
                        .flat_map(|r| r.into_inner())
                        .filter(|r| r.as_rule() == Rule::expr)
                        .map(|e| self.expr(e)),
                ),
                Rule::probe => st.probes.push(self.probe(q)),
                Rule::hook => st.hooks.push(self.hook(q)),
                _ => {}
            }
        }
        st
    }

    fn condition(&self, p: Pair<Rule>) -> Condition {
        let span = self.span(&p);
        let mut c = Condition {
            comparisons: vec![],
            ops: vec![],
            span,
        };
        for q in p.into_inner() {
            match q.as_rule() {
                Rule::comparison => {
                    let mut it = q.into_inner();
                    let path = it.next().expect("grammar");
                    let op = it.next().expect("grammar").as_str().to_string();
                    let value = self.expr(it.next().expect("grammar"));
                    c.comparisons.push(Comparison {
                        quantity: path.as_str().to_string(),
                        span: self.span(&path),
                        op,
                        value,
                    });
                }
                Rule::logic_op => c.ops.push(q.as_str().to_string()),
                _ => {}
            }
        }
        c
    }

    fn probe(&self, p: Pair<Rule>) -> Probe {
        let mut it = p
            .into_inner()
            .filter(|q| !matches!(q.as_rule(), Rule::k_probe | Rule::semi));
        let kind = it.next().expect("grammar: probe has a kind");
        let mut pr = Probe {
            kind: kind.as_str().to_string(),
            span: self.span(&kind),
            on: None,
            args: vec![],
            every: None,
        };
        let mut after_on = false;
        for q in it {
            match q.as_rule() {
                Rule::k_on => after_on = true,
                Rule::ident if after_on => {
                    pr.on = Some((q.as_str().to_string(), self.span(&q)));
                    after_on = false;
                }
                Rule::probe_arg => {
                    let mut a = q.into_inner();
                    let k = a.next().expect("grammar");
                    let _eq = a.next();
                    let v = self.value(a.next().expect("grammar"));
                    pr.args.push(Assign {
                        key: k.as_str().to_string(),
                        key_span: self.span(&k),
                        value: v,
                    });
                }
                Rule::every => {
                    pr.every = q
                        .into_inner()
                        .find(|r| r.as_rule() == Rule::expr)
                        .map(|e| self.expr(e))
                }
                _ => {}
            }
        }
        pr
    }

    fn sweep(&self, p: Pair<Rule>) -> Sweep {
        let span = self.span(&p);
        let mut sw = Sweep { span, axes: vec![] };
        for q in p.into_inner().filter(|q| q.as_rule() == Rule::sweep_axis) {
            let mut it = q
                .into_inner()
                .filter(|r| !matches!(r.as_rule(), Rule::eq | Rule::semi));
            let key = it.next().expect("grammar");
            let vals = it.next().expect("grammar");
            let vspan = self.span(&vals);
            let values = match vals.as_rule() {
                Rule::range => {
                    let mut e = vals
                        .into_inner()
                        .filter(|r| r.as_rule() == Rule::expr)
                        .map(|r| self.expr(r));
                    let a = e.next().expect("grammar");
                    let b = e.next().expect("grammar");
                    AxisValues::Range(a, b, e.next())
                }
                _ => AxisValues::List(
                    vals.into_inner()
                        .filter(|r| r.as_rule() == Rule::expr)
                        .map(|r| self.expr(r))
                        .collect(),
                ),
            };
            sw.axes.push(SweepAxis {
                key: key.as_str().to_string(),
                key_span: self.span(&key),
                values,
                span: vspan,
            });
        }
        sw
    }

    fn hook(&self, p: Pair<Rule>) -> Hook {
        let mut it = p.into_inner().filter(|q| {
            !matches!(
                q.as_rule(),
                Rule::k_hook | Rule::eq | Rule::k_rhai | Rule::semi
            )
        });
        let point = it.next().expect("grammar: hook has a point");
        let mut h = Hook {
            point: point.as_str().to_string(),
            span: self.span(&point),
            every: None,
            stage: None,
            code: HookCode::Inline(String::new(), self.span(&point)),
        };
        let mut after_in = false;
        for q in it {
            match q.as_rule() {
                Rule::every => {
                    h.every = q
                        .into_inner()
                        .find(|r| r.as_rule() == Rule::expr)
                        .map(|e| self.expr(e))
                }
                Rule::k_in => after_in = true,
                Rule::ident if after_in => {
                    h.stage = Some((q.as_str().to_string(), self.span(&q)));
                    after_in = false;
                }
                Rule::rhai_block => {
                    let body = q
                        .into_inner()
                        .find(|r| r.as_rule() == Rule::rhai_body)
                        .expect("grammar");
                    h.code = HookCode::Inline(body.as_str().to_string(), self.span(&body));
                }
                Rule::string => {
                    let inner = q
                        .clone()
                        .into_inner()
                        .next()
                        .map(|r| r.as_str().to_string())
                        .unwrap_or_default();
                    h.code = HookCode::File(inner, self.span(&q));
                }
                _ => {}
            }
        }
        h
    }

    fn expr(&self, p: Pair<Rule>) -> Expr {
        let span = self.span(&p);
        match p.as_rule() {
            Rule::expr | Rule::term => {
                let mut it = p.into_inner();
                let mut acc = self.expr(it.next().expect("grammar: operand"));
                while let Some(op) = it.next() {
                    let rhs = self.expr(it.next().expect("grammar: operand"));
                    let s = Span::new(self.file, acc.span().start, rhs.span().end);
                    acc = Expr::Binary(
                        op.as_str().chars().next().unwrap_or('+'),
                        Box::new(acc),
                        Box::new(rhs),
                        s,
                    );
                }
                acc
            }
            Rule::factor => {
                let mut it = p.into_inner();
                let base = self.expr(it.next().expect("grammar: base"));
                match (it.next(), it.next()) {
                    (Some(_pow), Some(exp)) => {
                        Expr::Binary('^', Box::new(base), Box::new(self.expr(exp)), span)
                    }
                    _ => base,
                }
            }
            Rule::unary => {
                let inner: Vec<_> = p.into_inner().collect();
                let negs = inner.iter().filter(|q| q.as_rule() == Rule::neg).count();
                let atom = inner
                    .into_iter()
                    .find(|q| q.as_rule() != Rule::neg)
                    .expect("grammar: atom");
                let mut e = self.expr(atom);
                for _ in 0..negs {
                    e = Expr::Neg(Box::new(e), span);
                }
                e
            }
            Rule::paren => self.expr(p.into_inner().next().expect("grammar")),
            Rule::call => {
                let mut it = p.into_inner();
                let name = it.next().expect("grammar").as_str().to_string();
                Expr::Call(name, it.map(|q| self.expr(q)).collect(), span)
            }
            Rule::path => Expr::Path(p.as_str().to_string(), span),
            Rule::quantity => {
                let mut value = 0.0;
                let mut unit = Vec::new();
                for q in p.into_inner() {
                    match q.as_rule() {
                        Rule::number => value = q.as_str().parse().unwrap_or(f64::NAN),
                        Rule::unit => {
                            let mut sign = 1;
                            for u in q.into_inner() {
                                match u.as_rule() {
                                    Rule::unit_op => sign = if u.as_str() == "/" { -1 } else { 1 },
                                    Rule::unit_pow => {
                                        let mut parts = u.into_inner();
                                        let name = parts
                                            .next()
                                            .map(|n| n.as_str().to_string())
                                            .unwrap_or_default();
                                        // An exponent too large for i32 is kept as
                                        // i32::MAX, which the checker refuses (never 1).
                                        let exp: i32 = parts
                                            .next()
                                            .map_or(1, |e| e.as_str().parse().unwrap_or(i32::MAX));
                                        unit.push((name, sign * exp));
                                    }
                                    _ => {}
                                }
                            }
                        }
                        _ => {}
                    }
                }
                Expr::Quantity { value, unit, span }
            }
            _ => Expr::Path(p.as_str().to_string(), span),
        }
    }
}

/// Severity helper for callers that only need to know whether parsing failed.
pub fn is_error(d: &Diagnostic) -> bool {
    d.severity == Severity::Error
}

/// What to type instead of a character that looks like ASCII, or does not show at all, but is
/// not what the grammar reads: (the fix, whether the character is invisible).
fn lookalike(c: char) -> Option<(String, bool)> {
    let plain = |s: &str| Some((format!("`{s}`"), false));
    match c {
        '\u{00A0}' | '\u{2000}'..='\u{200A}' | '\u{202F}' | '\u{205F}' | '\u{3000}' => {
            Some(("a plain space".into(), true))
        }
        '\u{200B}'..='\u{200F}'
        | '\u{00AD}'
        | '\u{2060}'..='\u{2064}'
        | '\u{FEFF}'
        | '\u{202A}'..='\u{202E}'
        | '\u{2066}'..='\u{2069}' => Some(("nothing: delete it".into(), true)),
        '\u{2010}'..='\u{2015}' | '\u{2212}' | '\u{FE63}' => plain("-"),
        '\u{201C}' | '\u{201D}' | '\u{201E}' | '\u{201F}' | '\u{00AB}' | '\u{00BB}' => plain("\""),
        '\u{2018}' | '\u{2019}' | '\u{201A}' | '\u{2032}' => plain("\""),
        '\u{00D7}' | '\u{2217}' | '\u{2715}' => plain("*"),
        '\u{00F7}' | '\u{2215}' | '\u{2044}' => plain("/"),
        '\u{FF01}'..='\u{FF5E}' => {
            let a = char::from_u32(c as u32 - 0xFEE0).unwrap_or('?');
            Some((format!("`{a}`"), false))
        }
        _ => latin_twin(c).map(|l| (format!("the Latin letter `{l}`"), false)),
    }
}

/// The Latin letter a Cyrillic or Greek letter is drawn like (in most fonts, identically).
fn latin_twin(c: char) -> Option<char> {
    const TWINS: &[(char, char)] = &[
        ('а', 'a'),
        ('е', 'e'),
        ('о', 'o'),
        ('р', 'p'),
        ('с', 'c'),
        ('у', 'y'),
        ('х', 'x'),
        ('і', 'i'),
        ('ј', 'j'),
        ('ѕ', 's'),
        ('ԁ', 'd'),
        ('һ', 'h'),
        ('ԛ', 'q'),
        ('ԝ', 'w'),
        ('А', 'A'),
        ('В', 'B'),
        ('Е', 'E'),
        ('К', 'K'),
        ('М', 'M'),
        ('Н', 'H'),
        ('О', 'O'),
        ('Р', 'P'),
        ('С', 'C'),
        ('Т', 'T'),
        ('Х', 'X'),
        ('У', 'Y'),
        ('І', 'I'),
        ('Ј', 'J'),
        ('Ѕ', 'S'),
        ('ο', 'o'),
        ('ν', 'v'),
        ('α', 'a'),
        ('ι', 'i'),
        ('κ', 'k'),
        ('ρ', 'p'),
        ('Ο', 'O'),
        ('Α', 'A'),
        ('Β', 'B'),
        ('Ε', 'E'),
        ('Ζ', 'Z'),
        ('Η', 'H'),
        ('Ι', 'I'),
        ('Κ', 'K'),
        ('Μ', 'M'),
        ('Ν', 'N'),
        ('Ρ', 'P'),
        ('Τ', 'T'),
        ('Χ', 'X'),
        ('Υ', 'Y'),
    ];
    TWINS.iter().find(|(t, _)| *t == c).map(|(_, l)| *l)
}

/// `U+00A0 NO-BREAK SPACE`.
pub(crate) fn code_point(c: char) -> String {
    match unicode_names2::name(c) {
        Some(n) => format!("U+{:04X} {n}", c as u32),
        None => format!("U+{:04X}", c as u32),
    }
}

/// A syntax error caused by a character that is invisible or looks like another: the first
/// such character on the error's line (outside comments and strings), or a non-ASCII character
/// exactly where the parse stopped, named by its code point, with what to type instead.
fn odd_char(text: &str, file: usize, at: usize) -> Option<Diagnostic> {
    let at = at.min(text.len());
    let line_start = text[..at].rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let mut chars = text[line_start..line_end].char_indices().peekable();
    let mut found = None;
    while let Some((i, c)) = chars.next() {
        let i = line_start + i;
        match c {
            '/' if chars.peek().is_some_and(|(_, n)| *n == '/') => break,
            '#' => break,
            '"' => {
                while chars.next_if(|(_, n)| *n != '"').is_some() {}
                chars.next();
            }
            c if !c.is_ascii() && (lookalike(c).is_some() || i == at) => {
                found = Some((i, c));
                break;
            }
            _ => {}
        }
    }
    let (i, c) = found?;
    let (message, help) = match lookalike(c) {
        Some((fix, invisible)) => (
            format!(
                "{} is not allowed here ({})",
                code_point(c),
                match (invisible, fix.as_str()) {
                    (true, "a plain space") => "it looks like a space".to_string(),
                    (true, _) => "it does not show in most editors".to_string(),
                    (false, f) => format!("it looks like {f}"),
                }
            ),
            format!(
                "replace it with {fix}; such characters come in when text is pasted from a PDF, \
                 a web page or a word processor"
            ),
        ),
        None => (
            format!("unexpected character {}", code_point(c)),
            "names, keys and units are ASCII; non-ASCII text belongs in comments and strings \
             (`±`, `·`, `µs` are the exceptions)"
                .into(),
        ),
    };
    Some(lints::diag(
        lints::SYNTAX,
        Span::new(file, i, i + c.len_utf8()),
        message,
        Some(help),
    ))
}

/// At a syntax error at the end of the file: the `{` that is never closed. Braces in comments
/// and strings do not count. Where a `}` closes a `{` whose line is indented differently, that
/// `{` is the likely culprit (the `}` was meant for an outer one); otherwise the innermost
/// unclosed `{`.
fn unclosed_brace(text: &str, file: usize) -> Option<Diagnostic> {
    let indent = |at: usize| {
        let start = text[..at].rfind('\n').map_or(0, |i| i + 1);
        let line = &text[start..];
        (
            line.len() - line.trim_start_matches([' ', '\t']).len(),
            start,
        )
    };
    let mut open: Vec<usize> = Vec::new();
    let mut suspect = None;
    let mut chars = text.char_indices().peekable();
    while let Some((i, c)) = chars.next() {
        match c {
            '/' if chars.peek().is_some_and(|(_, n)| *n == '/') => {
                while chars.next_if(|(_, n)| *n != '\n').is_some() {}
            }
            '/' if chars.peek().is_some_and(|(_, n)| *n == '*') => {
                chars.next();
                let mut prev = ' ';
                for (_, n) in chars.by_ref() {
                    if prev == '*' && n == '/' {
                        break;
                    }
                    prev = n;
                }
            }
            '#' if chars.peek().is_none_or(|(_, n)| *n != '{') => {
                while chars.next_if(|(_, n)| *n != '\n').is_some() {}
            }
            '"' => {
                while chars.next_if(|(_, n)| *n != '"' && *n != '\n').is_some() {}
                chars.next();
            }
            '{' => open.push(i),
            '}' => {
                if let Some(o) = open.pop() {
                    let (close_indent, close_line) = indent(i);
                    let first_on_line = text[close_line..i].trim().is_empty();
                    if suspect.is_none() && first_on_line && indent(o).0 != close_indent {
                        suspect = Some((o, i));
                    }
                }
            }
            _ => {}
        }
    }
    let innermost = *open.last()?;
    let (at, help) = match suspect {
        Some((o, close)) => {
            let line = |b: usize| text[..b].matches('\n').count() + 1;
            (
                o,
                format!(
                    "the `}}` on line {} is indented like an outer block, not like this line: \
                     close this `{{` before it",
                    line(close)
                ),
            )
        }
        None => (innermost, "add the matching `}`".to_string()),
    };
    Some(lints::diag(
        lints::SYNTAX,
        Span::new(file, at, at + 1),
        "this `{` is never closed".to_string(),
        Some(help),
    ))
}
