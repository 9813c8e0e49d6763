//! The syntax tree of a `.silo` file; every node carries its byte span in its source.

use crate::diag::Span;

/// A parsed file.
#[derive(Debug, Clone, Default)]
pub struct File {
    /// `import "…"` statements.
    pub imports: Vec<Import>,
    /// Top-level members outside any experiment (defaults for importers).
    pub defaults: Vec<Member>,
    /// Experiments.
    pub experiments: Vec<Experiment>,
}

/// `import "path"`.
#[derive(Debug, Clone)]
pub struct Import {
    /// The path as written.
    pub path: String,
    /// Span of the string.
    pub span: Span,
}

/// `experiment NAME { … }`.
#[derive(Debug, Clone)]
pub struct Experiment {
    /// Name.
    pub name: String,
    /// Span of the name.
    pub span: Span,
    /// Members in source order.
    pub members: Vec<Member>,
}

/// Anything that can appear in an experiment body (or at top level).
#[derive(Debug, Clone)]
pub enum Member {
    /// `silo { … }`, `grains { … }`, …
    Block(Block),
    /// `stage NAME [: KIND] { … }`
    Stage(Stage),
    /// `sweep { … }`
    Sweep(Sweep),
    /// `hook NAME … = rhai …`
    Hook(Hook),
    /// `probe KIND on STAGE …` at experiment level.
    Probe(Probe),
    /// `let NAME = value`
    Let(Assign),
    /// `path = value` (e.g. `dt = …`, `seed = …`, `grains.count = …`)
    Assign(Assign),
}

/// A block of key assignments.
#[derive(Debug, Clone)]
pub struct Block {
    /// Block name (`silo`, `grains`, `contact`, `integrator`, `neighbor`).
    pub name: String,
    /// Span of the name.
    pub span: Span,
    /// Assignments.
    pub assigns: Vec<Assign>,
}

/// `key = value`.
#[derive(Debug, Clone)]
pub struct Assign {
    /// Key path as written (`width`, `grains.count`).
    pub key: String,
    /// Span of the key.
    pub key_span: Span,
    /// The value.
    pub value: Value,
}

/// A value: an expression, optionally `± half-width`.
#[derive(Debug, Clone)]
pub struct Value {
    /// The central expression.
    pub expr: Expr,
    /// The `± expr` part, if any.
    pub pm: Option<Expr>,
    /// Span of the whole value.
    pub span: Span,
}

/// A stage.
#[derive(Debug, Clone)]
pub struct Stage {
    /// Stage name.
    pub name: String,
    /// Span of the name.
    pub span: Span,
    /// Explicit kind after `:`.
    pub kind: Option<(String, Span)>,
    /// Key assignments.
    pub assigns: Vec<Assign>,
    /// `until` conditions.
    pub until: Option<Condition>,
    /// `check every N steps`: the cadence of the `until` condition (one expected; more are
    /// reported by the checker).
    pub check: Vec<Expr>,
    /// Probes.
    pub probes: Vec<Probe>,
    /// Hooks.
    pub hooks: Vec<Hook>,
}

/// `until a < x or b > y`.
#[derive(Debug, Clone)]
pub struct Condition {
    /// Comparisons, joined by `or`/`and` (see `ops`).
    pub comparisons: Vec<Comparison>,
    /// `or`/`and` between consecutive comparisons.
    pub ops: Vec<String>,
    /// Span of the whole condition.
    pub span: Span,
}

/// `quantity OP expr`.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// Left-hand quantity (`kinetic_energy`, `time`).
    pub quantity: String,
    /// Its span.
    pub span: Span,
    /// `<`, `<=`, `>`, `>=`.
    pub op: String,
    /// Threshold.
    pub value: Expr,
}

/// `probe KIND [on STAGE] [arg = value]* [every N steps]`.
#[derive(Debug, Clone)]
pub struct Probe {
    /// Probe kind.
    pub kind: String,
    /// Span of the kind.
    pub span: Span,
    /// Target stage, for experiment-level probes.
    pub on: Option<(String, Span)>,
    /// Arguments.
    pub args: Vec<Assign>,
    /// Cadence expression (steps, or a time).
    pub every: Option<Expr>,
}

/// `sweep { axis = range | list; … }`.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// Span of the `sweep` keyword.
    pub span: Span,
    /// Axes.
    pub axes: Vec<SweepAxis>,
}

/// One sweep axis.
#[derive(Debug, Clone)]
pub struct SweepAxis {
    /// Parameter path.
    pub key: String,
    /// Its span.
    pub key_span: Span,
    /// Values.
    pub values: AxisValues,
    /// Span of the values.
    pub span: Span,
}

/// The values of a sweep axis.
#[derive(Debug, Clone)]
pub enum AxisValues {
    /// `a ..= b [step s]`.
    Range(Expr, Expr, Option<Expr>),
    /// `[a, b, …]`.
    List(Vec<Expr>),
}

/// `hook POINT [every N steps] [in STAGE] = rhai { … } | rhai "file.rhai"`.
#[derive(Debug, Clone)]
pub struct Hook {
    /// Hook point name.
    pub point: String,
    /// Its span.
    pub span: Span,
    /// Cadence.
    pub every: Option<Expr>,
    /// Stage restriction.
    pub stage: Option<(String, Span)>,
    /// Inline code or a file path.
    pub code: HookCode,
}

/// Where a hook's rhai code comes from.
#[derive(Debug, Clone)]
pub enum HookCode {
    /// Inline source and the span of its body.
    Inline(String, Span),
    /// A `.rhai` file path and the span of the string.
    File(String, Span),
}

/// An expression.
#[derive(Debug, Clone)]
pub enum Expr {
    /// A number with an optional unit.
    Quantity {
        /// The number as written.
        value: f64,
        /// Unit factors: (name, exponent).
        unit: Vec<(String, i32)>,
        /// Span.
        span: Span,
    },
    /// A name or dotted path.
    Path(String, Span),
    /// Unary minus.
    Neg(Box<Expr>, Span),
    /// Binary operation (`+ - * / ^`).
    Binary(char, Box<Expr>, Box<Expr>, Span),
    /// Function call.
    Call(String, Vec<Expr>, Span),
}

impl Expr {
    /// Span of the expression.
    pub fn span(&self) -> Span {
        match self {
            Expr::Quantity { span, .. }
            | Expr::Path(_, span)
            | Expr::Neg(_, span)
            | Expr::Binary(_, _, _, span)
            | Expr::Call(_, _, span) => *span,
        }
    }
}
