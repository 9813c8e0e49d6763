//! Checkpoints and resume: `checkpoint.json` written atomically during a run (synced by a
//! thread of its own, behind the run), read back by `--resume` only for the very plan it was
//! written for.

use crate::manifest::{MANIFEST, Manifest};
use crate::report::Ctx;
use silo_dem::run::{Checkpointer, RunState, Sink, Summary};
use silo_dem::{Backend, Model, Snapshot, init};
use silo_io::write_atomic;
use silo_plan::Plan;
use std::path::{Path, PathBuf};

/// What `silo run --resume DIR` continues: DIR is a results folder (an experiment's, or one
/// point's) whose manifests name the `.silo` file, the output root, the experiment and the
/// overrides it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct ResumeTarget {
    /// The `.silo` file.
    pub source: PathBuf,
    /// The output root (`--out`).
    pub out: PathBuf,
    /// The experiment.
    pub experiment: Option<String>,
    /// The run's `--set` overrides.
    pub sets: Vec<String>,
}

/// Reads the [`ResumeTarget`] of a results folder.
pub fn resume_target(dir: &Path) -> Result<ResumeTarget, String> {
    let mut manifest_dir = dir.to_path_buf();
    if !dir.join(MANIFEST).exists() {
        let mut points: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| format!("{}: {e}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.join(MANIFEST).exists())
            .collect();
        points.sort();
        manifest_dir = points.into_iter().next().ok_or_else(|| {
            format!(
                "{} holds no manifest.json: not a silo results folder",
                dir.display()
            )
        })?;
    }
    let path = manifest_dir.join(MANIFEST);
    let m =
        Manifest::read(&manifest_dir)?.ok_or_else(|| format!("{}: not found", path.display()))?;
    let source = m
        .source
        .clone()
        .ok_or_else(|| format!("{} does not name its .silo file", path.display()))?;
    let out = m
        .out
        .clone()
        .ok_or_else(|| format!("{} does not name its output folder", path.display()))?;
    Ok(ResumeTarget {
        source: PathBuf::from(source),
        out: PathBuf::from(out),
        experiment: m.experiment().map(String::from),
        sets: m.overrides.clone(),
    })
}

/// Writes `checkpoint.json` (plan, driver state, full backend snapshot, sink state) atomically.
///
/// The state is taken (downloaded, encoded) when the checkpoint is due; the file is written and
/// synced to disk by a thread of its own while the run goes on, because the sync waits on the
/// disk for milliseconds and, in an ensemble, every point waits for the slowest. One write is in
/// flight at a time, in order: the next checkpoint, a failure record and [`Ckpt::finish`] wait
/// for it first, and take its error if it failed. Until a write has renamed its file into place
/// the previous checkpoint is the one on disk, whole, so a crash meanwhile resumes from that.
pub(crate) struct Ckpt {
    pub path: PathBuf,
    pub plan: serde_json::Value,
    pub every: u64,
    pub next: u64,
    /// Step of the last checkpoint this run saved (written and synced).
    pub saved_at: Option<u64>,
    /// The write in flight and the step of its state.
    pub writing: Option<(u64, std::thread::JoinHandle<silo_dem::Result<()>>)>,
}

/// What `checkpoint.json` holds, encoded straight from the run's values rather than through a
/// `serde_json::Value` tree of the whole state (its top-level keys in the order the map-built
/// file had them; read back through the same types, so the order inside does not matter).
#[derive(serde::Serialize)]
struct CheckpointFile<'a> {
    plan: &'a serde_json::Value,
    /// The sink's state, as the sink encoded it (a JSON string inside the file).
    sink: &'a str,
    snapshot: &'a Snapshot,
    state: &'a RunState,
    version: u32,
}

impl Ckpt {
    /// A checkpointer writing to `path` every `every` steps from step `step` (0: only where the
    /// driver asks, at stage starts, interruptions and the end).
    pub(crate) fn new(path: PathBuf, plan: serde_json::Value, every: u64, step: u64) -> Ckpt {
        Ckpt {
            path,
            plan,
            every,
            next: step + every,
            saved_at: None,
            writing: None,
        }
    }

    /// Waits for the write in flight, if any: its error, if it failed.
    pub(crate) fn finish(&mut self) -> silo_dem::Result<()> {
        let Some((step, handle)) = self.writing.take() else {
            return Ok(());
        };
        match handle.join() {
            Ok(Ok(())) => {
                self.saved_at = Some(step);
                Ok(())
            }
            Ok(Err(e)) => Err(e),
            Err(_) => Err(ckpt_err(std::io::Error::other(format!(
                "the thread writing {} stopped before it finished",
                self.path.display()
            )))),
        }
    }
}

impl Drop for Ckpt {
    /// A write still in flight is finished, never cut off by the process's end.
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

impl Checkpointer for Ckpt {
    fn due(&mut self, step: u64) -> bool {
        self.every > 0 && step >= self.next
    }
    fn save(
        &mut self,
        state: &RunState,
        backend: &dyn Backend,
        sink: &dyn Sink,
    ) -> silo_dem::Result<()> {
        self.save_snapshot(state, backend.download()?, sink)
    }
    fn save_snapshot(
        &mut self,
        state: &RunState,
        snapshot: Snapshot,
        sink: &dyn Sink,
    ) -> silo_dem::Result<()> {
        self.finish()?;
        // The state at this step, taken here; encoded, written and synced behind the run.
        let step = snapshot.step;
        let sink_state = sink.save_state()?;
        let (state, plan, path) = (state.clone(), self.plan.clone(), self.path.clone());
        let write = move || {
            let file = CheckpointFile {
                plan: &plan,
                sink: &sink_state,
                snapshot: &snapshot,
                state: &state,
                version: 1,
            };
            let bytes = serde_json::to_vec(&file).map_err(ckpt_err)?;
            write_atomic(&path, &bytes).map_err(ckpt_err)
        };
        let handle = std::thread::Builder::new()
            .name("checkpoint".into())
            .spawn(write)
            .map_err(ckpt_err)?;
        self.writing = Some((step, handle));
        self.next = step + self.every;
        Ok(())
    }
    fn at_stage_start(&self) -> bool {
        self.every > 0
    }
    fn failed(
        &mut self,
        error: &silo_dem::DemError,
        backend: &dyn Backend,
    ) -> silo_dem::Result<()> {
        // checkpoint.json is the last good state; beside it, the state the error left, to
        // inspect (which grain, where), never to resume from. The write in flight first: its
        // step is the last good one only once it is on disk; if it failed, the record says so
        // (the run's own error stays the one reported).
        let flushed = self.finish();
        let path = self.path.with_file_name("failure.json");
        let j = serde_json::json!({
            "error": error.to_string(),
            "step": backend.step(),
            "last_good_checkpoint_step": self.saved_at,
            "last_checkpoint_write_error": flushed.err().map(|e| e.to_string()),
            "snapshot": backend.download().ok(),
        });
        let bytes = serde_json::to_vec(&j).map_err(ckpt_err)?;
        write_atomic(&path, &bytes).map_err(ckpt_err)
    }
}

/// A checkpoint or failure record that cannot be encoded or written (write_atomic's errors
/// name the file and the bytes).
fn ckpt_err(e: impl std::error::Error + Send + Sync + 'static) -> silo_dem::DemError {
    silo_dem::DemError::Checkpoint(silo_dem::Cause::new(e))
}

/// Where two plans (as JSON) differ, as `key: old → new`; `None` when they are the same plan.
/// A hook's `origin` (the `file:line` it was read from, which depends on how the file was
/// named on the command line) is not part of the plan's identity: its source is; nor is
/// `point_meta` (how the tables type the sweep coordinates).
pub fn plan_difference(old: &serde_json::Value, new: &serde_json::Value) -> Option<String> {
    fn strip(v: &serde_json::Value) -> serde_json::Value {
        // Through `Plan`, so fields added since the checkpoint was written take their defaults.
        let mut v = serde_json::from_value::<Plan>(v.clone())
            .ok()
            .and_then(|p| serde_json::to_value(p).ok())
            .unwrap_or_else(|| v.clone());
        if let Some(hooks) = v.get_mut("hooks").and_then(|h| h.as_array_mut()) {
            for h in hooks {
                if let Some(o) = h.as_object_mut() {
                    o.remove("origin");
                }
            }
        }
        // How the sweep coordinates are typed in the tables changes no result (and plans
        // checkpointed before it existed lack it).
        if let Some(o) = v.as_object_mut() {
            o.remove("point_meta");
        }
        v
    }
    fn first_diff(a: &serde_json::Value, b: &serde_json::Value, path: &str) -> Option<String> {
        use serde_json::Value::{Array, Object};
        match (a, b) {
            (Object(x), Object(y)) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                keys.into_iter().find_map(|k| {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => first_diff(u, v, &p),
                        (u, v) => Some(format!("{p}: {} → {}", show(u), show(v))),
                    }
                })
            }
            (Array(x), Array(y)) if x.len() == y.len() => x
                .iter()
                .zip(y)
                .enumerate()
                .find_map(|(i, (u, v))| first_diff(u, v, &format!("{path}[{i}]"))),
            _ if a == b => None,
            _ => Some(format!("{path}: {} → {}", show(Some(a)), show(Some(b)))),
        }
    }
    fn show(v: Option<&serde_json::Value>) -> String {
        match v {
            None => "(absent)".into(),
            Some(v) => {
                let s = v.to_string();
                if s.chars().count() > 60 {
                    format!("{}…", s.chars().take(60).collect::<String>())
                } else {
                    s
                }
            }
        }
    }
    first_diff(&strip(old), &strip(new), "")
}

/// A point ready to run: its model, where it starts, and what it resumes.
pub(crate) struct Prepared {
    pub model: Model,
    pub plan_json: serde_json::Value,
    pub ckpt_path: PathBuf,
    pub resume: Option<(RunState, String)>,
    pub start: Snapshot,
    /// The summary of a point that had finished (nothing to run).
    pub done: Option<Summary>,
}

/// Reads a point's checkpoint when resuming; [`Prepared::done`] when the point had finished.
pub(crate) fn prepare(
    ctx: &Ctx,
    plan: &Plan,
    dir: &Path,
    resume_asked: bool,
) -> Result<Prepared, String> {
    let model = Model::from_plan(plan).map_err(|e| e.to_string())?;
    let plan_json = serde_json::to_value(plan).map_err(|e| e.to_string())?;
    let ckpt_path = dir.join("checkpoint.json");
    let mut resume: Option<(RunState, Snapshot, String)> = None;
    if resume_asked && ckpt_path.exists() {
        let bytes =
            std::fs::read(&ckpt_path).map_err(|e| format!("{}: {e}", ckpt_path.display()))?;
        let j: serde_json::Value = serde_json::from_slice(&bytes)
            .map_err(|e| format!("{} is not a valid checkpoint: {e}", ckpt_path.display()))?;
        if let Some(diff) = plan_difference(&j["plan"], &plan_json) {
            return Err(format!(
                "{} was written for a different plan (the .silo file changed: {diff}): run \
                 without --resume, or into another --out",
                ckpt_path.display()
            ));
        }
        let state: RunState = serde_json::from_value(j["state"].clone())
            .map_err(|e| format!("checkpoint state: {e}"))?;
        let snap_check: Snapshot = serde_json::from_value(j["snapshot"].clone())
            .map_err(|e| format!("checkpoint snapshot: {e}"))?;
        if state.stage < plan.stages.len() {
            silo_dem::run::validate_resume(plan, &state, &snap_check).map_err(|why| {
                format!(
                    "{} cannot be resumed: {why}; the file is damaged or was edited — run \
                     without --resume to start this point afresh",
                    ckpt_path.display()
                )
            })?;
        }
        if state.stage >= plan.stages.len() {
            ctx.say(&format!("  already completed: {}", dir.display()));
            let summary = Manifest::read(dir)
                .ok()
                .flatten()
                .ok_or_else(|| "no manifest".to_string())
                .and_then(|m| m.summary())
                .map_err(|e| format!("{}: no summary in manifest.json: {e}", dir.display()))?;
            return Ok(Prepared {
                model,
                plan_json,
                ckpt_path,
                resume: None,
                start: snap_check,
                done: Some(summary),
            });
        }
        let snap = snap_check;
        ctx.say(&format!(
            "  resuming from step {} (stage `{}`)",
            snap.step, plan.stages[state.stage].name
        ));
        resume = Some((
            state,
            snap,
            j["sink"].as_str().unwrap_or_default().to_string(),
        ));
    }
    let (start, resume) = match resume {
        Some((state, snap, sink)) => (snap, Some((state, sink))),
        None => (
            init::initial_snapshot(plan).map_err(|e| e.to_string())?,
            None,
        ),
    };
    Ok(Prepared {
        model,
        plan_json,
        ckpt_path,
        resume,
        start,
        done: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plan's identity leaves out the hooks' origins and the tables' typing of the sweep
    /// coordinates, and names the first key that really differs.
    #[test]
    fn plan_identity_ignores_origins_and_point_meta() {
        let mut p = Plan::paper(100, 3);
        p.point = vec![("seed".into(), 3.0)];
        let old = serde_json::to_value(&p).unwrap(); // as checkpointed before point_meta
        p.point_meta = vec![silo_plan::AxisMeta {
            unit: String::new(),
            integer: true,
        }];
        let new = serde_json::to_value(&p).unwrap();
        assert!(new.get("point_meta").is_some());
        assert_eq!(plan_difference(&old, &new), None);
        let mut q = p.clone();
        q.grains.friction = 0.7;
        let d = plan_difference(&new, &serde_json::to_value(&q).unwrap()).unwrap();
        assert!(d.starts_with("grains.friction"), "{d}");
        // The default cap rule is not written, so a checkpoint from before `contact.cap`
        // existed is the same plan; another rule is a different one, named.
        assert!(new["contact"].get("cap").is_none());
        let mut c = p.clone();
        c.contact.cap = silo_plan::CapRule::Clamp;
        let clamped = serde_json::to_value(&c).unwrap();
        assert_eq!(clamped["contact"]["cap"], "clamp");
        let d = plan_difference(&new, &clamped).unwrap();
        assert!(d.starts_with("contact.cap"), "{d}");
    }

    /// A checkpoint is handed to a thread of its own: `save` returns with the write in flight,
    /// `finish` waits for it and only then counts its step as saved; the file is the whole
    /// state. A write that cannot be made (its folder is a file) is told by `finish`, by the
    /// next `save` (which writes nothing over it), and in `failure.json`, which keeps the
    /// run's own error and the last step that was saved.
    #[test]
    fn checkpoints_are_written_behind_the_run_and_their_errors_kept() {
        let d = tempfile::tempdir().unwrap();
        let plan = Plan::paper(20, 1);
        let start = init::initial_snapshot(&plan).unwrap();
        let backend =
            silo_dem::CpuBackend::new(Model::from_plan(&plan).unwrap(), &start, 1).unwrap();
        let sink = silo_dem::run::MemorySink::default();
        let state = |stage| RunState {
            stage,
            done: 0,
            base_samples: vec![],
        };
        let path = d.path().join("checkpoint.json");
        let mut c = Ckpt::new(path.clone(), serde_json::json!({"p": 1}), 100, 0);
        assert!(!c.due(99) && c.due(100));
        c.save(&state(1), &backend, &sink).unwrap();
        assert!(c.writing.is_some() && c.saved_at.is_none());
        c.finish().unwrap();
        assert_eq!(c.saved_at, Some(0));
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(
            (j["state"]["stage"].as_u64(), j["plan"]["p"].as_u64()),
            (Some(1), Some(1))
        );
        assert_eq!(j["snapshot"]["grains"]["x"].as_array().unwrap().len(), 20);
        // Two saves in a row: the second waits for the first; the file is the second's.
        c.save(&state(2), &backend, &sink).unwrap();
        c.save(&state(3), &backend, &sink).unwrap();
        drop(c); // finishes the write in flight
        let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(j["state"]["stage"].as_u64(), Some(3));

        let file = d.path().join("a-file");
        std::fs::write(&file, b"x").unwrap();
        let mut bad = Ckpt::new(file.join("checkpoint.json"), serde_json::json!({}), 0, 0);
        bad.save(&state(1), &backend, &sink).unwrap(); // handed off
        let e = bad.finish().unwrap_err().to_string();
        assert!(e.contains("a-file"), "{e}");
        assert!(bad.saved_at.is_none());
        bad.save(&state(1), &backend, &sink).unwrap();
        let e = bad
            .save(&state(2), &backend, &sink)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a-file"), "{e}");
        // The failure record beside a good checkpoint: the run's error, the last saved step,
        // the write's error.
        let mut c = Ckpt::new(path.clone(), serde_json::json!({}), 0, 0);
        c.save(&state(1), &backend, &sink).unwrap();
        let err = silo_dem::DemError::Checkpoint(silo_dem::Cause::new(std::io::Error::other(
            "the run's own error",
        )));
        c.failed(&err, &backend).unwrap();
        let f: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.path().join("failure.json")).unwrap()).unwrap();
        assert!(
            f["error"].as_str().unwrap().contains("the run's own error"),
            "{f}"
        );
        assert_eq!(f["last_good_checkpoint_step"].as_u64(), Some(0));
        assert!(f["last_checkpoint_write_error"].is_null(), "{f}");
    }
}
