//! The run driver: executes a plan's stages on a backend, samples its probes at their cadence,
//! calls hooks at named points, and hands every measurement to a sink. Knows no file format and
//! no scripting language: those live behind the [`Sink`] and [`Hooks`] traits.

use crate::backend::{Backend, Cadence, Sampling};
use crate::error::{DemError, FailureClass, Result};
use crate::measure::{Observation, ObserveRequest};
use silo_plan::{HookPoint, Plan, ProbeKind, StageKind};

/// Where measurements go (Parquet files, memory, …).
pub trait Sink {
    /// A stage begins at `step`.
    fn stage_started(&mut self, _stage: &str, _step: u64) -> Result<()> {
        Ok(())
    }
    /// A probe of `stage` sampled `obs`.
    fn sample(
        &mut self,
        stage: &str,
        probe: &ProbeKind,
        obs: &Observation,
        backend: &dyn Backend,
    ) -> Result<()>;
    /// A hook recorded an event or a value.
    fn event(&mut self, _stage: &str, _step: u64, _name: &str, _value: f64) -> Result<()> {
        Ok(())
    }
    /// The run ended (normally or not); flush everything. The backend is released by now
    /// ([`Backend::release`]): its step and time are still there, its state is not.
    fn finish(&mut self, _summary: &Summary, _backend: &dyn Backend) -> Result<()> {
        Ok(())
    }
    /// Everything the sink holds, for a checkpoint (JSON).
    fn save_state(&self) -> Result<String> {
        Ok(String::new())
    }
}

/// What a hook sees.
#[derive(Debug, Clone)]
pub struct HookView<'a> {
    /// Current stage.
    pub stage: &'a str,
    /// Step count.
    pub step: u64,
    /// Simulated time [s].
    pub time: f64,
    /// The latest observation (forces, energy, base, height).
    pub obs: &'a Observation,
    /// Mean base normal force over the stage's samples so far [dyn].
    pub base_normal_mean: f64,
    /// Number of grains.
    pub grains: usize,
}

/// What a hook asks for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HookActions {
    /// New base velocity [cm/s].
    pub base_velocity: Option<f64>,
    /// End the current stage now.
    pub end_stage: bool,
    /// Named events or values to record: (name, value).
    pub records: Vec<(String, f64)>,
    /// Lines to log.
    pub logs: Vec<String>,
}

/// Code run at named points. The default does nothing, so runs without hooks pay nothing.
pub trait Hooks {
    /// Runs the hooks registered for `point` (index into `plan.hooks` for `Sample`).
    fn call(&mut self, _hook: usize, _view: &HookView) -> Result<HookActions> {
        Ok(HookActions::default())
    }
}

/// No hooks.
impl Hooks for () {}

/// A float that JSON may hold as `null`: serde_json writes a NaN (a failed run's kinetic
/// energy, an unmeasured σ_zz) as `null`, so reading it back must give NaN, not an error.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// One line per run: the headline numbers. In a manifest, a value that is not a number is
/// `null`, and so are σ_zz and its error when no `wall_forces` sample was taken.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Steps taken.
    pub steps: u64,
    /// Simulated time [s].
    #[serde(deserialize_with = "f64_or_nan")]
    pub time: f64,
    /// Base stress σ_zz = F_base / L averaged over the second half of the last stage's
    /// wall-force samples [dyn/cm] (paper §IV: "after a transient").
    #[serde(deserialize_with = "f64_or_nan")]
    pub base_stress: f64,
    /// Standard error of that mean by blocking (Flyvbjerg–Petersen, [`crate::stats`]): the
    /// samples are correlated, so σ/√n would understate it many times over [dyn/cm].
    #[serde(deserialize_with = "f64_or_nan")]
    pub base_stress_stderr: f64,
    /// Samples in that average.
    pub base_stress_samples: usize,
    /// Effective number of independent samples in it, s² / stderr² (0 without samples).
    #[serde(default, deserialize_with = "f64_or_nan")]
    pub base_stress_n_eff: f64,
    /// Column height at the end: the mean height of the column's upper envelope above the
    /// base ([`crate::measure::envelope_height`]) [cm]. What ρ_b and Janssen fits use.
    #[serde(deserialize_with = "f64_or_nan")]
    pub column_height: f64,
    /// Top of the highest grain above the base at the end, max(z + R) − z_b [cm].
    #[serde(default, deserialize_with = "f64_or_nan")]
    pub column_top: f64,
    /// Bulk density ρ_b = Σm / (L × column_height) [g/cm²].
    #[serde(deserialize_with = "f64_or_nan")]
    pub bulk_density: f64,
    /// Global ψ6 at the end.
    #[serde(deserialize_with = "f64_or_nan")]
    pub psi6: f64,
    /// Kinetic energy at the end [erg].
    #[serde(deserialize_with = "f64_or_nan")]
    pub kinetic_energy: f64,
    /// Grains.
    pub grains: usize,
    /// Total grain mass Σm [g] (the weight is Σm·g).
    #[serde(deserialize_with = "f64_or_nan")]
    pub mass: f64,
    /// How the run ended.
    pub status: RunStatus,
    /// What kind of error ended the run, when one did (sets `silo run`'s exit code).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<FailureClass>,
}

/// How a run stands or ended, as `manifest.json` and the summary tables spell it:
/// `running`, `completed`, `interrupted` (stopped by a signal, resumable) or `failed: WHY`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum RunStatus {
    /// Stepping now (or killed without a chance to say otherwise).
    #[default]
    Running,
    /// Every stage ran to its end.
    Completed,
    /// Stopped on request after a checkpoint; `silo run --resume` continues it.
    Interrupted,
    /// Ended by an error (its one-line report).
    Failed(String),
}

impl RunStatus {
    /// Reads the written form; anything that is not one of the three words is a failure
    /// (its text with a leading `failed: ` dropped).
    pub fn parse(s: &str) -> RunStatus {
        match s {
            "running" => RunStatus::Running,
            "completed" => RunStatus::Completed,
            "interrupted" => RunStatus::Interrupted,
            other => RunStatus::Failed(
                other
                    .strip_prefix("failed: ")
                    .or_else(|| other.strip_prefix("failed"))
                    .unwrap_or(other)
                    .to_string(),
            ),
        }
    }

    /// The one word of the state: `running`, `completed`, `interrupted` or `failed`.
    pub fn word(&self) -> &'static str {
        match self {
            RunStatus::Running => "running",
            RunStatus::Completed => "completed",
            RunStatus::Interrupted => "interrupted",
            RunStatus::Failed(_) => "failed",
        }
    }

    /// Whether the run ended with every stage done.
    pub fn is_completed(&self) -> bool {
        *self == RunStatus::Completed
    }

    /// Whether the run ended in an error.
    pub fn is_failed(&self) -> bool {
        matches!(self, RunStatus::Failed(_))
    }
}

impl std::fmt::Display for RunStatus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunStatus::Failed(why) => write!(f, "failed: {why}"),
            s => f.write_str(s.word()),
        }
    }
}

impl serde::Serialize for RunStatus {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for RunStatus {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Ok(RunStatus::parse(&s))
    }
}

/// Progress reports for a UI (called after every batch).
pub trait Progress {
    /// `done` of `total` steps of `stage` (total is an upper bound for settle stages).
    fn update(&mut self, _stage: &str, _done: u64, _total: u64, _time: f64) {}
    /// A log line from a hook.
    fn log(&mut self, _line: &str) {}
    /// Whether the user asked to stop (Ctrl-C): the driver stops after the current batch.
    fn interrupted(&self) -> bool {
        false
    }
}

impl Progress for () {}

/// Where a run stands between two batches: with the backend's snapshot and the sink's state,
/// enough to continue it exactly (see [`run_from`]).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunState {
    /// Index into `plan.stages` of the stage in progress (`stages.len()` when finished).
    pub stage: usize,
    /// Steps of that stage already taken.
    pub done: u64,
    /// Base-stress samples of that stage so far [dyn/cm].
    pub base_samples: Vec<f64>,
}

/// Saves checkpoints; the default never does.
pub trait Checkpointer {
    /// Whether a checkpoint is due at `step`.
    fn due(&mut self, _step: u64) -> bool {
        false
    }
    /// Saves one. Called only between batches, where continuing means advancing.
    fn save(&mut self, _state: &RunState, _backend: &dyn Backend, _sink: &dyn Sink) -> Result<()> {
        Ok(())
    }
    /// [`Checkpointer::save`] of `snapshot`, the backend's state already downloaded at this
    /// step (the run's end, whose state is downloaded for the summary and its backend released
    /// before the files are written).
    fn save_snapshot(
        &mut self,
        _state: &RunState,
        _snapshot: crate::state::Snapshot,
        _sink: &dyn Sink,
    ) -> Result<()> {
        Ok(())
    }
    /// Whether a checkpoint is wanted when a stage begins (after its start hooks), so that a
    /// run that fails always has a good state to inspect and resume from. Default: never.
    fn at_stage_start(&self) -> bool {
        false
    }
    /// The run failed at the backend's current step with `error`; the last checkpoint saved
    /// (if any) is the last good state. Called before the summary is written.
    fn failed(&mut self, _error: &DemError, _backend: &dyn Backend) -> Result<()> {
        Ok(())
    }
}

impl Checkpointer for () {}

/// Runs every stage of `plan` after the first (the fill, which made the backend's state).
/// Stops early, keeping everything measured, on a backend error or an interruption; the
/// returned summary says how it ended.
pub fn run(
    plan: &Plan,
    backend: &mut dyn Backend,
    sink: &mut dyn Sink,
    hooks: &mut dyn Hooks,
    progress: &mut dyn Progress,
) -> Result<Summary> {
    run_from(plan, backend, sink, hooks, progress, &mut (), None)
}

/// [`run`], saving checkpoints through `ckpt`, and optionally continuing from `resume` (with the
/// backend and sink restored from the same checkpoint): the continuation takes exactly the
/// batches the uninterrupted run would have taken, so it ends bitwise identically.
pub fn run_from(
    plan: &Plan,
    backend: &mut dyn Backend,
    sink: &mut dyn Sink,
    hooks: &mut dyn Hooks,
    progress: &mut dyn Progress,
    ckpt: &mut dyn Checkpointer,
    resume: Option<RunState>,
) -> Result<Summary> {
    let dt = plan.integrator.dt;
    let mut base_samples: Vec<f64> = Vec::new();
    let mut status = RunStatus::Completed;
    let result = (|| -> Result<()> {
        for (si, stage) in plan.stages.iter().enumerate() {
            if matches!(stage.kind, StageKind::Fill(_))
                || resume.as_ref().is_some_and(|r| si < r.stage)
            {
                continue;
            }
            let resumed = resume.as_ref().filter(|r| r.stage == si);
            if progress.interrupted() {
                status = RunStatus::Interrupted;
                return Ok(());
            }
            let limit = stage.max_steps(dt);
            let (ke_below, v_start) = match &stage.kind {
                StageKind::Settle(s) => (
                    s.kinetic_energy_below.map(|e| (e, s.check_every.max(1))),
                    0.0,
                ),
                StageKind::Lower(l) => (None, l.base_velocity),
                StageKind::Custom(c) => (None, c.base_velocity),
                StageKind::Fill(_) => (None, 0.0),
            };
            match resumed {
                Some(r) => base_samples = r.base_samples.clone(),
                None => {
                    base_samples.clear();
                    sink.stage_started(&stage.name, backend.step())?;
                    backend.set_base_velocity(v_start)?;
                }
            }
            let hooks_here: Vec<usize> = plan
                .hooks
                .iter()
                .enumerate()
                .filter(|(_, h)| h.stage.as_deref().is_none_or(|s| s == stage.name))
                .map(|(i, _)| i)
                .collect();
            // Who set the base velocity last in this stage (a hook: velocity, origin).
            let mut set_by: Option<(f64, String)> = None;
            let call = |point: HookPoint,
                        set_by: &mut Option<(f64, String)>,
                        hooks: &mut dyn Hooks,
                        backend: &mut dyn Backend,
                        sink: &mut dyn Sink,
                        progress: &mut dyn Progress,
                        base_mean: f64,
                        due: &dyn Fn(&silo_plan::Hook) -> bool|
             -> Result<bool> {
                let mut end = false;
                let mut obs = None;
                for &i in &hooks_here {
                    let h = &plan.hooks[i];
                    if h.point != point || !due(h) {
                        continue;
                    }
                    if obs.is_none() {
                        obs = Some(backend.observe(&ObserveRequest::default())?);
                    }
                    let o = obs.as_ref().expect("set above");
                    let view = HookView {
                        stage: &stage.name,
                        step: backend.step(),
                        time: backend.time(),
                        obs: o,
                        base_normal_mean: base_mean,
                        grains: backend.grains(),
                    };
                    let a = hooks.call(i, &view)?;
                    if let Some(v) = a.base_velocity {
                        if !v.is_finite() {
                            return Err(DemError::InvalidParameter {
                                name: "hook base velocity",
                                value: v,
                                reason: format!("set by the hook at {}", h.origin),
                            });
                        }
                        backend.set_base_velocity(v)?;
                        *set_by = Some((v, h.origin.clone()));
                    }
                    for (name, value) in &a.records {
                        sink.event(&stage.name, backend.step(), name, *value)?;
                    }
                    for l in &a.logs {
                        progress.log(l);
                    }
                    end |= a.end_stage;
                }
                Ok(end)
            };
            let mean = |v: &[f64]| {
                if v.is_empty() {
                    0.0
                } else {
                    v.iter().sum::<f64>() / v.len() as f64
                }
            };
            if resumed.is_none()
                && call(
                    HookPoint::StageStart,
                    &mut set_by,
                    hooks,
                    backend,
                    sink,
                    progress,
                    0.0,
                    &|_| true,
                )?
            {
                call(
                    HookPoint::StageEnd,
                    &mut set_by,
                    hooks,
                    backend,
                    sink,
                    progress,
                    0.0,
                    &|_| true,
                )?;
                continue;
            }
            let mut done = resumed.map(|r| r.done).unwrap_or(0);
            if resumed.is_none() && limit > 0 && ckpt.at_stage_start() {
                let state = RunState {
                    stage: si,
                    done: 0,
                    base_samples: vec![],
                };
                ckpt.save(&state, backend, sink)?;
            }
            // Every probe but snapshots (which copy the whole state) is sampled during the
            // advance, and the stage's condition is checked there
            // ([`Backend::advance_sampling`]): an ensemble's point then wakes only for its
            // snapshots, hooks, a met condition and the stage end. Same steps, same
            // observations, same tables, the same step at which the stage ends.
            let in_advance = |p: &silo_plan::Probe| !matches!(p.kind, ProbeKind::Snapshot);
            let sampled: Vec<&silo_plan::Probe> =
                stage.probes.iter().filter(|p| in_advance(p)).collect();
            while done < limit {
                // Next event: a snapshot or hook sample, the stage end (or a met condition), or
                // the next multiple of the longest batch in the run's own steps — the same
                // steps for every point of an ensemble, whatever step its stage began at, so
                // that those batch ends wake all its points at once rather than each at its
                // own phase (a trajectory does not depend on where its batches end).
                let mb = backend.max_batch().max(1);
                let mut next = (limit - done).min(mb - backend.step() % mb);
                for p in stage.probes.iter().filter(|p| !in_advance(p)) {
                    next = next.min(p.every - done % p.every);
                }
                for &i in &hooks_here {
                    let h = &plan.hooks[i];
                    if h.point == HookPoint::Sample {
                        next = next.min(h.every - done % h.every);
                    }
                }
                // The probes and the stage's condition inside the advance (which ends at the
                // first check that meets the condition).
                let cadence = |every: u64| Cadence {
                    first: every - done % every,
                    every,
                };
                let sampling = Sampling {
                    record: sampled
                        .iter()
                        .map(|p| (cadence(p.every), request(&p.kind)))
                        .collect(),
                    stop: ke_below.map(|(below, every)| (cadence(every), below)),
                };
                let mut taken = Vec::new();
                let advanced = backend.advance_sampling(next, &sampling, &mut taken);
                // Samples taken before a failure are kept, as when they were batches of their own.
                let mut obs_cache: Option<Observation> = None;
                for (i, o) in taken {
                    let p = sampled[i];
                    if matches!(p.kind, ProbeKind::WallForces) {
                        base_samples.push(o.walls.base_normal / plan.silo.width);
                    }
                    sink.sample(&stage.name, &p.kind, &o, backend)?;
                    obs_cache = Some(o);
                }
                done += advanced.map_err(|e| blame_hook(e, &set_by, dt))?;
                obs_cache = obs_cache.filter(|o| o.step == backend.step());
                for p in stage
                    .probes
                    .iter()
                    .filter(|p| !in_advance(p) && done.is_multiple_of(p.every))
                {
                    let o = backend.observe(&request(&p.kind))?;
                    sink.sample(&stage.name, &p.kind, &o, backend)?;
                    obs_cache = Some(o);
                }
                let base_mean = mean(&base_samples) * plan.silo.width;
                let end = call(
                    HookPoint::Sample,
                    &mut set_by,
                    hooks,
                    backend,
                    sink,
                    progress,
                    base_mean,
                    &|h| done.is_multiple_of(h.every),
                )?;
                progress.update(&stage.name, done, limit, backend.time());
                if let Some((threshold, _)) = ke_below.filter(|(_, e)| done.is_multiple_of(*e)) {
                    let ke = match &obs_cache {
                        Some(o) => o.kinetic_energy,
                        None => backend.observe(&ObserveRequest::default())?.kinetic_energy,
                    };
                    if ke < threshold {
                        break;
                    }
                }
                if end {
                    break;
                }
                // Between batches a checkpoint resumes exactly: save one when due, and where
                // an interruption stops the run.
                let stop = progress.interrupted();
                if done < limit && (stop || ckpt.due(backend.step())) {
                    let state = RunState {
                        stage: si,
                        done,
                        base_samples: base_samples.clone(),
                    };
                    ckpt.save(&state, backend, sink)?;
                }
                if stop {
                    status = RunStatus::Interrupted;
                    return Ok(());
                }
            }
            call(
                HookPoint::StageEnd,
                &mut set_by,
                hooks,
                backend,
                sink,
                progress,
                mean(&base_samples) * plan.silo.width,
                &|_| true,
            )?;
        }
        Ok(())
    })();
    if let Err(e) = &result {
        status = RunStatus::Failed(e.to_string());
        ckpt.failed(e, backend)?;
    }
    let o = backend.observe(&ObserveRequest {
        psi6: true,
        ..Default::default()
    })?;
    let tail = &base_samples[base_samples.len() / 2..];
    let n = tail.len();
    let m = if n > 0 {
        tail.iter().sum::<f64>() / n as f64
    } else {
        o.walls.base_normal / plan.silo.width
    };
    let blocked = crate::stats::block_sem(tail);
    let end = backend.download()?;
    // Nothing more is read from the backend: an ensemble's point of `silo run` leaves its group
    // here, so the others step on while this one writes its files.
    backend.release();
    let mass = end.grains.total_mass();
    let height = crate::measure::envelope_height(&end.grains, plan.silo.width, o.base_z);
    let summary = Summary {
        steps: backend.step(),
        time: backend.time(),
        base_stress: m,
        base_stress_stderr: blocked.map_or(0.0, |b| b.sem),
        base_stress_samples: n,
        base_stress_n_eff: blocked.map_or(0.0, |b| b.n_eff),
        column_height: height,
        column_top: o.column_height,
        bulk_density: if height > 0.0 {
            mass / (plan.silo.width * height)
        } else {
            0.0
        },
        psi6: o.psi6.map(|p| p.global).unwrap_or(0.0),
        kinetic_energy: o.kinetic_energy,
        grains: backend.grains(),
        mass,
        status,
        failure: result.as_ref().err().map(DemError::class),
    };
    sink.finish(&summary, backend)?;
    if result.is_ok() && summary.status.is_completed() {
        let state = RunState {
            stage: plan.stages.len(),
            done: 0,
            base_samples: vec![],
        };
        ckpt.save_snapshot(&state, end, sink)?;
    }
    result.map(|_| summary)
}

/// A grain too fast for the skin while a hook's base velocity is in force: say so, and which
/// hook, instead of the generic "reduce dt".
fn blame_hook(e: DemError, set_by: &Option<(f64, String)>, dt: f64) -> DemError {
    match (e, set_by) {
        (DemError::TooFast { step, grain, skin }, Some((velocity, origin))) => {
            let limit = 0.5 * skin / dt;
            let hint = if velocity.abs() > limit {
                format!(
                    ": faster than half the skin per step ({limit:.4} cm/s), so the base drags \
                     grains further than the neighbour list allows — slow the base in that hook \
                     (dt is not the problem)"
                )
            } else {
                "; the base is slower than half the skin per step, so check what else that hook \
                 does, then dt"
                    .to_string()
            };
            DemError::TooFastHookBase {
                step,
                grain,
                skin,
                velocity: *velocity,
                origin: origin.clone(),
                hint,
            }
        }
        (
            e @ (DemError::Escaped { .. }
            | DemError::NonFinite { .. }
            | DemError::NeighborOverflow { .. }),
            Some((velocity, origin)),
        ) if *velocity != 0.0 => DemError::HookBase {
            source: Box::new(e),
            velocity: *velocity,
            origin: origin.clone(),
        },
        (e, _) => e,
    }
}

/// Checks that a checkpoint's driver state and snapshot can belong to `plan`: the stage index
/// is one the driver checkpoints in, its steps fit the stage, the snapshot's step, time, grain
/// count and (for plans without hooks, whose base follows the stages alone) base motion agree.
/// The error names the field and what it should be.
pub fn validate_resume(
    plan: &Plan,
    state: &RunState,
    snap: &crate::state::Snapshot,
) -> std::result::Result<(), String> {
    let dt = plan.integrator.dt;
    let n = plan.stages.len();
    let Some(stage) = plan.stages.get(state.stage) else {
        return Err(format!(
            "state.stage = {} but the plan has {n} stages",
            state.stage
        ));
    };
    if matches!(stage.kind, StageKind::Fill(_)) {
        return Err(format!(
            "state.stage = {} is the fill stage `{}`, which is never checkpointed",
            state.stage, stage.name
        ));
    }
    let limit = stage.max_steps(dt);
    if state.done > limit {
        return Err(format!(
            "state.done = {} exceeds the {limit} steps of stage `{}`",
            state.done, stage.name
        ));
    }
    if snap.step < state.done {
        return Err(format!(
            "snapshot.step = {} is below the {} steps done in stage `{}`",
            snap.step, state.done, stage.name
        ));
    }
    let earlier: u64 = plan.stages[..state.stage]
        .iter()
        .map(|s| s.max_steps(dt))
        .fold(0u64, |a, b| a.saturating_add(b));
    if snap.step - state.done > earlier {
        return Err(format!(
            "snapshot.step = {} but the stages before `{}` take at most {earlier} steps and {}              were done in it",
            snap.step, stage.name, state.done
        ));
    }
    let t = snap.step as f64 * dt;
    if !snap.time.is_finite() || (snap.time - t).abs() > 1e-9 * t.max(1.0) {
        return Err(format!(
            "snapshot.time = {} s but {} steps of {dt} s are {t} s",
            snap.time, snap.step
        ));
    }
    if snap.grains.len() != plan.grains.count {
        return Err(format!(
            "snapshot.grains holds {} grains but the plan has {}",
            snap.grains.len(),
            plan.grains.count
        ));
    }
    if snap.base.step0 > snap.step || !snap.base.z0.is_finite() || !snap.base.velocity.is_finite() {
        return Err(format!(
            "snapshot.base = {:?} is not a base motion at step {}",
            snap.base, snap.step
        ));
    }
    if plan.hooks.is_empty() {
        // The base moves only as the stages say: at rest while settling, at the stage's
        // velocity while lowering (custom stages keep their starting velocity).
        let velocity = |s: &silo_plan::Stage| match &s.kind {
            StageKind::Lower(l) => l.base_velocity,
            StageKind::Custom(c) => c.base_velocity,
            _ => 0.0,
        };
        let mut z = plan.silo.base_height;
        for s in &plan.stages[..state.stage] {
            z += velocity(s) * (s.max_steps(dt) as f64 * dt);
        }
        let v = velocity(stage);
        z += v * (state.done as f64 * dt);
        let here = snap.base.height(snap.step, dt);
        if snap.base.velocity != v {
            return Err(format!(
                "snapshot.base.velocity = {} cm/s but stage `{}` moves the base at {v} cm/s",
                snap.base.velocity, stage.name
            ));
        }
        if (here - z).abs() > 1e-9 * z.abs().max(1.0) {
            return Err(format!(
                "snapshot.base puts the base at z = {here} cm at step {}, but the stages put it \
                 at {z} cm",
                snap.step
            ));
        }
    }
    Ok(())
}

/// What an observation must include for a probe.
pub fn request(kind: &ProbeKind) -> ObserveRequest {
    match kind {
        ProbeKind::WallProfile { bin } => ObserveRequest {
            wall_profile: Some(*bin),
            ..Default::default()
        },
        ProbeKind::StressField {
            cells_across,
            assignment,
        } => ObserveRequest {
            stress: Some((*cells_across, *assignment)),
            ..Default::default()
        },
        ProbeKind::WallForceDistribution => ObserveRequest {
            wall_contacts: true,
            ..Default::default()
        },
        ProbeKind::Psi6 => ObserveRequest {
            psi6: true,
            ..Default::default()
        },
        ProbeKind::WallForces | ProbeKind::Snapshot => ObserveRequest::default(),
    }
}

/// A sink that keeps everything in memory (tests, small runs).
#[derive(Debug, Default)]
pub struct MemorySink {
    /// (stage, probe, observation) in sampling order.
    pub samples: Vec<(String, ProbeKind, Observation)>,
    /// (stage, step, name, value) recorded by hooks.
    pub events: Vec<(String, u64, String, f64)>,
    /// The final summary.
    pub summary: Option<Summary>,
}

impl Sink for MemorySink {
    fn sample(
        &mut self,
        stage: &str,
        probe: &ProbeKind,
        obs: &Observation,
        _b: &dyn Backend,
    ) -> Result<()> {
        self.samples
            .push((stage.to_string(), probe.clone(), obs.clone()));
        Ok(())
    }
    fn event(&mut self, stage: &str, step: u64, name: &str, value: f64) -> Result<()> {
        self.events
            .push((stage.to_string(), step, name.to_string(), value));
        Ok(())
    }
    fn finish(&mut self, summary: &Summary, _b: &dyn Backend) -> Result<()> {
        self.summary = Some(summary.clone());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    /// A summary with values that are not numbers goes through JSON (where serde_json writes
    /// them as null) and comes back, as `silo collect` reads the points' manifests.
    #[test]
    fn summary_round_trips_through_json_with_nulls() {
        let s = Summary {
            kinetic_energy: f64::NAN,
            base_stress: 2.5,
            status: RunStatus::Failed("x".into()),
            failure: Some(FailureClass::Simulation),
            ..Summary::default()
        };
        let mut v = serde_json::to_value(&s).unwrap();
        assert!(v["kinetic_energy"].is_null());
        v["base_stress"] = serde_json::Value::Null;
        let back: Summary = serde_json::from_value(v).unwrap();
        assert!(back.kinetic_energy.is_nan() && back.base_stress.is_nan());
        assert_eq!(back.failure, Some(FailureClass::Simulation));
        assert_eq!(back.status, s.status);
        // A completed run's manifest carries no `failure` at all.
        let ok = serde_json::to_value(Summary::default()).unwrap();
        assert!(ok.get("failure").is_none());
    }

    use super::*;
    use silo_plan::{Lower, Stage};

    /// The paper's plan with a 0.1 s lowering at −1 cm/s after its settle stage.
    fn plan() -> Plan {
        let mut p = Plan::paper(50, 1);
        p.stages.push(Stage {
            name: "lower".into(),
            kind: StageKind::Lower(Lower {
                base_velocity: -1.0,
                duration: 0.1,
            }),
            probes: vec![],
        });
        p
    }

    /// A consistent checkpoint `done` steps into the lowering, after `settled` settle steps.
    fn lowering_at(p: &Plan, settled: u64, done: u64) -> (RunState, crate::state::Snapshot) {
        let dt = p.integrator.dt;
        let mut snap = crate::init::initial_snapshot(p).unwrap();
        snap.step = settled + done;
        snap.time = snap.step as f64 * dt;
        snap.base = crate::state::BaseMotion {
            z0: p.silo.base_height,
            velocity: -1.0,
            step0: settled,
        };
        let state = RunState {
            stage: 2,
            done,
            base_samples: vec![],
        };
        (state, snap)
    }

    /// TooFast under a hook's base velocity names the hook, and says whether the base itself
    /// is too fast for the skin; without a hook the error is left as it is.
    #[test]
    fn too_fast_blames_the_hook_that_set_the_base() {
        let fast = || DemError::TooFast {
            step: 7,
            grain: 3,
            skin: 0.1,
        };
        let dt = 1e-6; // half the skin per step: 5e4 cm/s
        let by = |v: f64| Some((v, "x.silo:4".to_string()));
        let m = blame_hook(fast(), &by(6e4), dt).to_string();
        assert!(
            m.contains("x.silo:4") && m.contains("slow the base in that hook"),
            "{m}"
        );
        assert!(!m.contains("reduce dt"), "{m}");
        let m = blame_hook(fast(), &by(1.0), dt).to_string();
        assert!(
            m.contains("x.silo:4") && m.contains("check what else that hook does"),
            "{m}"
        );
        let m = blame_hook(fast(), &None, dt).to_string();
        assert!(m.contains("reduce dt"), "{m}");
    }

    #[test]
    fn consistent_checkpoints_pass() {
        let p = plan();
        let (s, snap) = lowering_at(&p, 40_000, 1234);
        validate_resume(&p, &s, &snap).unwrap();
        let (s, snap) = lowering_at(&p, 40_000, 150_000); // the last step of the stage
        validate_resume(&p, &s, &snap).unwrap();
    }

    /// Impossible counters and a base out of place are refused with the field named.
    #[test]
    fn impossible_checkpoints_name_the_field() {
        let p = plan();
        let bad = |edit: &dyn Fn(&mut RunState, &mut crate::state::Snapshot), field: &str| {
            let (mut s, mut snap) = lowering_at(&p, 40_000, 1234);
            edit(&mut s, &mut snap);
            let err = validate_resume(&p, &s, &snap).unwrap_err();
            assert!(err.contains(field), "{field}: {err}");
        };
        bad(&|s, _| s.done = u64::MAX, "state.done");
        bad(&|s, _| s.done = 150_001, "state.done");
        bad(&|s, _| s.stage = 7, "state.stage");
        bad(&|s, _| s.stage = 0, "state.stage");
        bad(
            &|_, n| {
                n.step = u64::MAX;
                n.time = n.step as f64 * p.integrator.dt;
            },
            "snapshot.step",
        );
        bad(&|_, n| n.step = 1000, "snapshot.step");
        bad(&|_, n| n.time = 0.5, "snapshot.time");
        bad(&|_, n| n.time = f64::NAN, "snapshot.time");
        bad(&|_, n| n.base.velocity = -2.0, "snapshot.base.velocity");
        bad(&|_, n| n.base.z0 = 3.0, "snapshot.base puts the base");
        bad(&|_, n| n.base.step0 = n.step + 1, "snapshot.base");
        bad(&|_, n| n.grains.x.truncate(10), "snapshot.grains");
    }
}
