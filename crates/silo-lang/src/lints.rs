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
    LARGE_OUTPUT = "W0306", "large-output", Warning, "The probes of one stage would write more than 20 GiB for one point (stress-field cells × frames, snapshots × grains, …; the estimate is in the message).";
    SOFT_CONTACT = "W0307", "soft-contact", Warning, "Contacts so soft that a grain's own weight overlaps it by more than 1 % of R_ave (m g / k_n).";
    NOT_QUASI_STATIC = "W0308", "not-quasi-static", Warning, "A lower or custom stage moves the base faster than 10⁻² √(4 g R_ave), ten times the paper's quasi-static speed.";
    UNUSUAL_GRAVITY = "W0309", "unusual-gravity", Warning, "`gravity` set more than 20 % away from Earth's 981 cm/s².";
    UNUSUAL_FRICTION = "W0310", "unusual-friction", Warning, "A friction coefficient above 1.5.";
    LONG_RUN = "W0311", "long-run", Warning, "A sweep that `silo plan` prices at more than a day on one GPU.";
    PROBE_STAGE = "E0401", "probe-on-unknown-stage", Error, "A probe or hook names a stage that does not exist.";
    NEVER_ENDS = "E0402", "stage-never-ends", Error, "A stage with no time limit is followed by other stages that could never run.";
    EMPTY_SWEEP = "E0403", "empty-sweep-range", Error, "A sweep axis with no values.";
    HOOK_SCOPE = "E0404", "hook-stage-conflict", Error, "A hook written inside one stage says `in` another.";
    NEVER_RUNS = "E0405", "never-runs", Error, "A hook or probe on the fill stage, which takes no steps: it never runs.";
    LONG_CADENCE = "W0405", "cadence-longer-than-stage", Warning, "A hook or probe whose cadence is longer than every stage it runs in: it never runs (legitimate in a shortened test run, wrong in a real one).";
    CADENCE_IGNORED = "W0406", "cadence-ignored", Warning, "`every` on an `on_stage_start` or `on_stage_end` hook, which runs once per stage.";
    ENDS_AT_START = "W0407", "stage-skipped-at-start", Warning, "`end_stage()` in an `on_stage_start` hook: the stage ends before its first step.";
    UNSCOPED_HOOK = "W0408", "unscoped-hook", Warning, "A hook with no stage that ends stages or moves the base runs in every stage, and its code does not test `stage`.";
    UNSAMPLED_MEAN = "E0409", "unsampled-mean", Error, "A hook reads `base_normal_mean` in a stage with no `wall_forces` probe: it stays 0.";
    VELOCITY_RESET = "W0410", "velocity-reset", Warning, "`set_base_velocity()` at `on_stage_end`: the next stage sets its own base velocity.";
    STAGE_NAME = "E0411", "unknown-stage-name", Error, "Hook code compares `stage` with a name that is not a stage it runs in: never true.";
    SMALL_CELLS = "W0412", "cells-smaller-than-grain", Warning, "Stress-field cells smaller than one mean grain diameter.";
    SHORT_CADENCE = "W0413", "short-cadence", Warning, "A probe every fewer than 10 steps (a bare number) in a stage of at least 100 000 steps: seconds may have been meant.";
    DECIMAL_COMMA = "E0414", "decimal-comma", Error, "A sweep list written with decimal commas (`[0,2, 0,4]` is four values).";
    RANGE_END = "W0415", "range-misses-end", Warning, "A sweep range whose step does not land on its written end (`0.1..=0.8 step 0.3` stops at 0.7).";
    AXIS_NO_EFFECT = "W0416", "axis-changes-nothing", Warning, "A sweep axis whose values give identical plans (a seed where nothing is random, a `let` nothing depends on).";
    SET_AND_SWEPT = "W0417", "set-and-swept", Warning, "A key or `let` set in the file that the sweep also sets: the set value is never used.";
    SWEEP_REPLACED = "W0418", "sweep-replaces-import", Warning, "A sweep that replaces an imported file's sweep (and its axes) whole.";
    IMPORT_MISSING = "E0501", "import-missing", Error, "An imported file does not exist.";
    IMPORT_CYCLE = "E0502", "import-cycle", Error, "Files import each other in a cycle.";
    IMPORT_OVERRIDE = "W0503", "import-overrides-import", Warning, "Two imports set the same key (or `let`, or stage) and the later one, which does not import the earlier, wins; the checked file does not set it.";
    IMPORTED_EXPERIMENT = "W0504", "imported-experiment-ignored", Warning, "An imported file defines experiments: an import brings in only its top-level settings.";
    DUPLICATE_IMPORT = "W0505", "duplicate-import", Warning, "A file imports the same file twice.";
    RHAI = "E0601", "rhai-syntax", Error, "A hook's rhai code does not compile.";
    HOOK_API = "E0602", "hook-outside-host-api", Error, "A hook names a variable, function or module the host does not provide, calls a host function with the wrong number or type of arguments, mixes strings and numbers where that fails or is never true, reads a hook variable inside a function, or holds a literal over the sandbox's limits.";
    HOOK_SURPRISE = "W0603", "hook-surprise", Warning, "Hook code that runs, but likely not as meant: integer division (`1 / 5` is 0), `log` of a number (rhai's base-10 logarithm, not the run log).";
    UNUSED = "W0701", "unused-binding", Warning, "A `let` binding that nothing uses.";
}

/// The lint of one problem in hook code.
pub fn of_hook_problem(p: &crate::hooks::Problem) -> Lint {
    match (p.syntax, p.warning) {
        (true, _) => RHAI,
        (false, true) => HOOK_SURPRISE,
        (false, false) => HOOK_API,
    }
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
