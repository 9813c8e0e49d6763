//! The registry of diagnostic codes: one row per lint, in one table. `docs/lints.md` documents
//! every row; a test checks that the two agree.

use crate::diag::{Diagnostic, Severity, Span};

/// One lint: stable code, name ("allow <name>" reads naturally), severity, summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lint {
    /// Stable code.
    pub code: &'static str,
    /// Kebab-case name.
    pub name: &'static str,
    /// Default severity.
    pub severity: Severity,
    /// One-line summary.
    pub summary: &'static str,
}

macro_rules! lints {
    ($($id:ident = $code:literal, $name:literal, $sev:ident, $summary:literal;)*) => {
        $(
            #[doc = $summary]
            pub const $id: Lint = Lint { code: $code, name: $name, severity: Severity::$sev, summary: $summary };
        )*
        /// Every lint, in code order.
        pub const ALL: &[Lint] = &[$($id),*];
    };
}

lints! {
    SYNTAX = "E0001", "syntax-error", Error, "The text is not valid .silo syntax.";
    UNKNOWN_KEY = "E0101", "unknown-key", Error, "A block, stage or probe key that does not exist.";
    UNKNOWN_NAME = "E0102", "unknown-name", Error, "An expression names something that is not defined.";
    MISSING_REQUIRED = "E0103", "missing-required", Error, "A required value is not given.";
    DUPLICATE = "E0104", "duplicate-name", Error, "The same key, binding, stage or experiment is defined twice.";
    UNKNOWN_KIND = "E0105", "unknown-kind", Error, "An unknown stage kind, probe, hook point, lattice, cap rule or quantity.";
    FIRST_NOT_FILL = "E0106", "first-stage-not-fill", Error, "The first stage must place the grains (a fill stage).";
    BAD_OVERRIDE = "E0107", "invalid-override", Error, "A `--set KEY=VALUE` override that is not of that form or names a stage the experiment lacks.";
    DIMENSION = "E0201", "dimension-mismatch", Error, "Quantities of different dimensions are combined, or a value has the wrong dimension.";
    ARITHMETIC = "E0202", "invalid-arithmetic", Error, "An expression has no finite value (division by zero, sqrt of a negative, a fractional power of a unit).";
    OUT_OF_RANGE = "E0301", "value-out-of-range", Error, "A value outside its physical range (R ≤ 0, ΔR ≥ R_ave, μ < 0, e_n ∉ (0, 1], ρ ≤ 0, …).";
    TIMESTEP_ERROR = "E0302", "timestep-above-stability-limit", Error, "dt above t_coll/10: the contact cannot be integrated.";
    TIMESTEP_WARNING = "W0302", "timestep-above-accuracy-limit", Warning, "dt above t_coll/50: contacts are resolved by fewer than 50 steps.";
    NARROW_SILO = "E0303", "silo-narrower-than-three-grains", Error, "The silo is narrower than three maximum grain diameters.";
    LATTICE_OVERLAPS = "E0304", "lattice-overlaps", Error, "The lattice spacing is below one maximum diameter: grains would overlap.";
    LARGE_MEMORY = "W0305", "large-memory", Warning, "A run that needs more than 4 GiB of memory (its estimate is in the message), or a wall-profile bin so fine that its bins alone would.";
    PROBE_STAGE = "E0401", "probe-on-unknown-stage", Error, "A probe or hook names a stage that does not exist.";
    NEVER_ENDS = "E0402", "stage-never-ends", Error, "A stage with no time limit is followed by other stages that could never run.";
    EMPTY_SWEEP = "E0403", "empty-sweep-range", Error, "A sweep axis with no values.";
    IMPORT_MISSING = "E0501", "import-missing", Error, "An imported file does not exist.";
    IMPORT_CYCLE = "E0502", "import-cycle", Error, "Files import each other in a cycle.";
    IMPORT_OVERRIDE = "W0503", "import-overrides-import", Warning, "Two imports set the same key (or `let`, or stage) and the later one, which does not import the earlier, wins; the checked file does not set it.";
    IMPORTED_EXPERIMENT = "W0504", "imported-experiment-ignored", Warning, "An imported file defines experiments: an import brings in only its top-level settings.";
    DUPLICATE_IMPORT = "W0505", "duplicate-import", Warning, "A file imports the same file twice.";
    RHAI = "E0601", "rhai-syntax", Error, "A hook's rhai code does not compile.";
    HOOK_API = "E0602", "hook-outside-host-api", Error, "A hook names a variable, function or module the host does not provide, calls a host function with the wrong number or type of arguments, mixes strings and numbers where that fails or is never true, reads a hook variable inside a function, or holds a literal over the sandbox's limits.";
    UNUSED = "W0701", "unused-binding", Warning, "A `let` binding that nothing uses.";
}

/// Builds a diagnostic of `lint`.
pub fn diag(
    lint: Lint,
    span: Span,
    message: impl Into<String>,
    help: Option<String>,
) -> Diagnostic {
    Diagnostic {
        severity: lint.severity,
        code: lint.code,
        name: lint.name,
        message: message.into(),
        span,
        help,
    }
}
