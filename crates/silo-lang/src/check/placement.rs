//! Hooks and probes that would not run where, when or as they were meant to: checked against
//! the lowered stages of one point (their kinds, step counts and probes), since only the plan
//! says how long a stage is and what it samples.
//!
//! What the engine does (`silo_dem::run_from`): the fill stage places the grains and takes no
//! steps, so no probe samples and no hook runs there; a hook without a stage runs in every other
//! stage; `on_stage_start` and `on_stage_end` hooks run once (a cadence does not apply);
//! `on_sample` hooks and probes run when the stage's step count is a multiple of their cadence;
//! every stage sets its own base velocity when it begins; `base_normal_mean` is the mean of the
//! stage's `wall_forces` samples so far (0 without that probe).

use super::*;

/// One hook as written (`in_stage`: the stage it is written inside) and as lowered.
pub(super) struct PlacedHook<'a> {
    pub(super) ast: &'a ast::Hook,
    pub(super) in_stage: Option<String>,
    pub(super) lowered: plan::Hook,
}

fn steps_text(n: u64, dt: f64) -> String {
    format!("{n} steps ({} s)", crate::diag::num(n as f64 * dt))
}

/// The span of (`line`, `col`) of a hook's code: inside an inline body, that character; in a
/// `.rhai` file, the file's name in the `.silo` (where the hook is written).
fn code_span(h: &ast::Hook, pos: (usize, usize)) -> Span {
    match &h.code {
        HookCode::Inline(src, body) => super::rhai::inline_span(src, *body, pos),
        HookCode::File(_, span) => *span,
    }
}

pub(super) fn check_hooks(
    ev: &Eval,
    stages: &[plan::Stage],
    hooks: &[PlacedHook],
    dt: Option<f64>,
) {
    let is_fill = |s: &plan::Stage| matches!(s.kind, plan::StageKind::Fill(_));
    let stepping: Vec<&plan::Stage> = stages.iter().filter(|s| !is_fill(s)).collect();
    let names = |v: &[&plan::Stage]| {
        v.iter()
            .map(|s| format!("`{}`", s.name))
            .collect::<Vec<_>>()
            .join(", ")
    };
    for PlacedHook {
        ast: h,
        in_stage,
        lowered: hk,
    } in hooks
    {
        let point = h.point.as_str();
        if let (Some((s, span)), Some(w)) = (&h.stage, in_stage)
            && s != w
        {
            ev.err(
                lints::HOOK_SCOPE,
                *span,
                format!(
                    "this hook is written inside stage `{w}` but says `in {s}`: it runs in `{s}`, \
                     not in the stage around it"
                ),
                Some(format!(
                    "move it into stage `{s}`, or drop `in {s}` to run it in `{w}`"
                )),
            );
        }
        let runs_in: Vec<&plan::Stage> = match &hk.stage {
            Some(s) => stages.iter().filter(|t| &t.name == s).collect(),
            None => stepping.clone(),
        };
        if runs_in.is_empty() {
            continue; // an unknown stage: E0401 says so
        }
        if runs_in.iter().all(|s| is_fill(s)) {
            ev.err(
                lints::NEVER_RUNS,
                h.stage.as_ref().map_or(h.span, |(_, s)| *s),
                format!(
                    "a hook in the fill stage `{}` never runs: the fill places the grains \
                     without taking a step",
                    runs_in[0].name
                ),
                Some(format!(
                    "run it in a stage that steps ({})",
                    names(&stepping)
                )),
            );
            continue;
        }
        if point != "on_sample"
            && let Some(e) = &h.every
        {
            ev.err(
                lints::CADENCE_IGNORED,
                e.span(),
                format!("`every` on an `{point}` hook is ignored: it runs once per stage"),
                Some(
                    "drop `every …`, or make it an `on_sample` hook to run it at a cadence".into(),
                ),
            );
        }
        if point == "on_sample"
            && let Some(dt) = dt
            && runs_in.iter().all(|s| hk.every > s.max_steps(dt))
        {
            let longest = runs_in
                .iter()
                .max_by_key(|s| s.max_steps(dt))
                .expect("not empty");
            ev.err(
                lints::LONG_CADENCE,
                h.every.as_ref().map_or(h.span, |e| e.span()),
                format!(
                    "this hook never runs: every {} steps, but stage `{}` lasts at most {}",
                    hk.every,
                    longest.name,
                    steps_text(longest.max_steps(dt), dt)
                ),
                Some("give it a cadence shorter than the stage (`every 100 steps`), or lengthen the stage".into()),
            );
        }
        let eff = crate::hooks::effects(&hk.source);
        let at = |pos: Option<(usize, usize)>| pos.map_or(h.span, |p| code_span(h, p));
        if point == "on_stage_start" && eff.ends_stage.is_some() {
            ev.err(
                lints::ENDS_AT_START,
                at(eff.ends_stage),
                format!(
                    "`end_stage()` in an `on_stage_start` hook ends {} before its first step: \
                     the stage is skipped",
                    if runs_in.len() == 1 {
                        format!("stage `{}`", runs_in[0].name)
                    } else {
                        format!("each of {}", names(&runs_in))
                    }
                ),
                Some(
                    "to end a stage when something happens, call it from an `on_sample` hook"
                        .into(),
                ),
            );
        }
        if hk.stage.is_none()
            && runs_in.len() > 1
            && eff.stage_names.is_empty()
            && (eff.ends_stage.is_some() || eff.sets_velocity.is_some())
        {
            let what = if eff.ends_stage.is_some() {
                "its `end_stage()` can end each of them"
            } else {
                "its `set_base_velocity()` moves the base in each of them"
            };
            ev.err(
                lints::UNSCOPED_HOOK,
                h.span,
                format!(
                    "a hook with no stage runs in every stage ({}): {what}",
                    names(&runs_in)
                ),
                Some(format!(
                    "scope it to the stage it is for: `hook {point} … in {} = rhai …`, or \
                     write it inside that stage",
                    runs_in.last().expect("not empty").name
                )),
            );
        }
        if point != "on_stage_start" && eff.reads_base_mean.is_some() {
            for s in runs_in.iter().filter(|s| {
                !s.probes
                    .iter()
                    .any(|p| matches!(p.kind, plan::ProbeKind::WallForces))
            }) {
                ev.err(
                    lints::UNSAMPLED_MEAN,
                    at(eff.reads_base_mean),
                    format!(
                        "`base_normal_mean` is the mean of the `wall_forces` samples, but stage \
                         `{}` has no `wall_forces` probe: it stays 0 there (so `base_normal > 2 * \
                         base_normal_mean` holds at the first sample)",
                        s.name
                    ),
                    Some(format!(
                        "add `probe wall_forces every 100 steps` to stage `{}`{}",
                        s.name,
                        if hk.stage.is_none() {
                            ", or scope the hook to the stage that has it"
                        } else {
                            ""
                        }
                    )),
                );
            }
        }
        if point == "on_stage_end" && eff.sets_velocity.is_some() {
            ev.err(
                lints::VELOCITY_RESET,
                at(eff.sets_velocity),
                "`set_base_velocity()` at `on_stage_end` has no effect: the next stage sets its \
                 own base velocity when it begins (a settle stage 0, a lower or custom stage its \
                 `base_velocity`)",
                Some(
                    "set it in the next stage's `on_stage_start` hook, or as that stage's \
                     `base_velocity`"
                        .into(),
                ),
            );
        }
        for (name, pos) in &eff.stage_names {
            if runs_in.iter().any(|s| &s.name == name) {
                continue;
            }
            let exists = stages.iter().any(|s| &s.name == name);
            ev.err(
                lints::STAGE_NAME,
                code_span(h, *pos),
                if exists {
                    format!(
                        "`stage == \"{name}\"` is never true here: this hook runs only in {}",
                        names(&runs_in)
                    )
                } else {
                    format!("`stage == \"{name}\"` is never true: there is no stage `{name}`")
                },
                did_you_mean(name, runs_in.iter().map(|s| s.name.as_str()))
                    .or(Some(format!("this hook runs in {}", names(&runs_in)))),
            );
        }
    }
}

/// Probes on the fill stage, probes whose cadence is longer than their stage, two probes of one
/// kind on one stage (their samples would land in one table), stress-field cells smaller than a
/// grain, and output that would fill a disk.
#[allow(clippy::too_many_arguments)]
pub(super) fn check_probes(
    ev: &Eval,
    scope: &Scope,
    sources: &Sources,
    stages: &[plan::Stage],
    dt: Option<f64>,
    width: Option<f64>,
    count: Option<f64>,
    radius: Option<f64>,
) {
    for st in stages {
        let written: Vec<&ast::Probe> = scope
            .stages
            .iter()
            .filter(|s| s.name == st.name)
            .flat_map(|s| s.probes.iter())
            .chain(
                scope
                    .probes
                    .iter()
                    .filter(|p| p.on.as_ref().is_some_and(|(s, _)| *s == st.name)),
            )
            .collect();
        let fill = matches!(st.kind, plan::StageKind::Fill(_));
        let steps = dt.map(|dt| st.max_steps(dt));
        let mut bytes = 0.0;
        for (i, p) in written.iter().enumerate() {
            if fill {
                ev.err(
                    lints::NEVER_RUNS,
                    p.span,
                    format!(
                        "a probe on the fill stage `{}` never samples: the fill takes no steps",
                        st.name
                    ),
                    Some("put it on a settle, lower or custom stage".into()),
                );
                continue;
            }
            if let Some(first) = written[..i].iter().find(|q| q.kind == p.kind) {
                let (line, _) = sources.line_col(first.span.file, first.span.start);
                ev.err(
                    lints::DUPLICATE,
                    p.span,
                    format!(
                        "a second `{}` probe on stage `{}` (the first is on line {line}): their \
                         samples would be written into one table",
                        p.kind, st.name
                    ),
                    Some("keep one probe of each kind on a stage".into()),
                );
            }
            let Some(every) = p
                .every
                .as_ref()
                .map_or(Some(100), |e| cadence_quiet(ev, e, dt))
            else {
                continue;
            };
            if let (Some(steps), Some(dt)) = (steps, dt)
                && every > steps
            {
                ev.err(
                    lints::LONG_CADENCE,
                    p.every.as_ref().map_or(p.span, |e| e.span()),
                    format!(
                        "probe `{}` never samples: every {every} steps, but stage `{}` lasts at \
                         most {}",
                        p.kind,
                        st.name,
                        steps_text(steps, dt)
                    ),
                    Some("give it a cadence shorter than the stage".into()),
                );
                continue;
            }
            // `every 2` where `every 2 s` was meant: a sample every 2 steps.
            if let (Some(steps), Some(dt), Some(e)) = (steps, dt, &p.every)
                && every < 10
                && steps >= 100_000
                && ev.expr(e).is_some_and(|q| q.dim == Dim::ONE)
            {
                ev.err(
                    lints::SHORT_CADENCE,
                    e.span(),
                    format!(
                        "probe `{}` every {every} step{}: {} samples in stage `{}`",
                        p.kind,
                        if every == 1 { "" } else { "s" },
                        crate::diag::num((steps / every) as f64),
                        st.name
                    ),
                    Some(format!(
                        "a bare number is a count of steps; if you meant seconds, write `every {every} s` ({} steps)",
                        crate::diag::num((every as f64 / dt).round())
                    )),
                );
            }
            let frames = steps.map(|s| (s / every.max(1)) as f64).unwrap_or(0.0);
            // Lowered again for its arguments (its diagnostics, if any, are already reported).
            let Some(pl) = lower_probe(ev, p, dt) else {
                continue;
            };
            match &pl.kind {
                plan::ProbeKind::StressField { cells_across, .. } => {
                    if let (Some(w), Some(r)) = (width, radius) {
                        let cell = w / *cells_across as f64;
                        if cell < 2.0 * r {
                            ev.err(
                                lints::SMALL_CELLS,
                                p.args
                                    .iter()
                                    .find(|a| a.key == "cells_across")
                                    .map_or(p.span, |a| a.value.span),
                                format!(
                                    "stress-field cells of {} cm are smaller than a grain (mean \
                                     diameter {} cm): most cells hold no contact in a frame, and \
                                     the field is noise at the cell scale",
                                    crate::diag::num(cell),
                                    crate::diag::num(2.0 * r)
                                ),
                                Some(format!(
                                    "use at most {} cells across (cells of one mean diameter, \
                                     as the paper's 20 across 20 cm)",
                                    (w / (2.0 * r)).floor().max(1.0)
                                )),
                            );
                        }
                        if let Some(n) = count {
                            // Rows of cells up to the column's height (packing ≈ 0.85), 7 f64 a cell.
                            let height = n * std::f64::consts::PI * r * r / (0.85 * w);
                            let cells = *cells_across as f64 * (height / cell).ceil().max(1.0);
                            bytes += cells * frames * 7.0 * 8.0;
                        }
                    }
                }
                plan::ProbeKind::Snapshot => {
                    // A LAMMPS dump line per grain: ≈ 90 bytes.
                    bytes += count.unwrap_or(0.0) * frames * 90.0;
                }
                plan::ProbeKind::WallForceDistribution => {
                    // Wall contacts ≈ grains along the walls and the base: ≈ 40 B each.
                    if let (Some(w), Some(n), Some(r)) = (width, count, radius) {
                        let height = n * std::f64::consts::PI * r * r / (0.85 * w);
                        bytes += (2.0 * height + w) / (2.0 * r) * frames * 40.0;
                    }
                }
                _ => bytes += frames * 120.0,
            }
        }
        let gib = bytes / (1u64 << 30) as f64;
        if gib > MAX_OUTPUT_GIB
            && let Some(p) = written.first()
        {
            ev.err(
                lints::LARGE_OUTPUT,
                p.span,
                format!(
                    "the probes of stage `{}` would write about {} GiB for one point (before \
                     compression)",
                    st.name,
                    crate::diag::num(gib)
                ),
                Some(
                    "sample less often (a larger `every`), use fewer cells or snapshots; the \
                     whole sweep writes this for every point"
                        .into(),
                ),
            );
        }
    }
}

/// Output of one point's probes above which `silo check` warns [GiB].
pub(super) const MAX_OUTPUT_GIB: f64 = 20.0;

/// A cadence in steps without reporting again what `lower_probe` reported.
fn cadence_quiet(ev: &Eval, e: &Expr, dt: Option<f64>) -> Option<u64> {
    super::lower::cadence_steps(ev, e, dt)?
        .ok()
        .and_then(super::lower::whole_steps)
}
