//! `manifest.json`, typed: what a point's folder says of its run (docs/outputs.md lists every
//! field). Written by `silo_io::ParquetSink` and the runner; read here.

use serde::{Deserialize, Serialize};
use silo_dem::RunStatus;
use silo_dem::run::Summary;
use std::path::Path;

/// The manifest's file name in a point's folder.
pub const MANIFEST: &str = "manifest.json";

/// A point's manifest. Fields the runner does not read stay in `rest`, so a manifest read and
/// written again loses nothing.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    /// How the run stands.
    pub status: RunStatus,
    /// The plan the point ran (CGS), as `silo plan --json` prints it.
    #[serde(default)]
    pub plan: serde_json::Value,
    /// The end-of-run summary, once the run ended (completed, interrupted or failed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub summary: Option<serde_json::Value>,
    /// The `.silo` file (absolute).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// The output root the run wrote into (absolute).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub out: Option<String>,
    /// The `--set` overrides.
    #[serde(default)]
    pub overrides: Vec<String>,
    /// `cpu` or `cuda`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub backend: Option<String>,
    /// The ensemble the point ran in, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ensemble: Option<serde_json::Value>,
    /// Particle-steps per second of wall time, end to end.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub particle_steps_per_second: Option<f64>,
    /// Everything else (times, device, seed, version, snapshots …).
    #[serde(flatten)]
    pub rest: serde_json::Map<String, serde_json::Value>,
}

impl Manifest {
    /// The manifest of the point in `dir`: `Ok(None)` when there is none, an error naming the
    /// file when it cannot be read or parsed.
    pub fn read(dir: &Path) -> Result<Option<Manifest>, String> {
        let p = dir.join(MANIFEST);
        let bytes = match std::fs::read(&p) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("{}: {e}", p.display())),
        };
        serde_json::from_slice(&bytes)
            .map(Some)
            .map_err(|e| format!("{}: {e}", p.display()))
    }

    /// The experiment's name, from the plan.
    pub fn experiment(&self) -> Option<&str> {
        self.plan["name"].as_str()
    }

    /// The summary, typed.
    pub fn summary(&self) -> Result<Summary, String> {
        serde_json::from_value(self.summary.clone().unwrap_or_default()).map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_manifest_round_trips_and_keeps_unknown_fields() {
        let dir = tempfile::tempdir().unwrap();
        assert!(Manifest::read(dir.path()).unwrap().is_none());
        let j = serde_json::json!({
            "status": "failed: output: a/forces.parquet: disk full",
            "plan": {"name": "janssen"},
            "overrides": ["seed=2"],
            "device": "cpu (2 threads)",
            "seed": 2,
        });
        std::fs::write(dir.path().join(MANIFEST), j.to_string()).unwrap();
        let m = Manifest::read(dir.path()).unwrap().unwrap();
        assert_eq!(
            m.status,
            RunStatus::Failed("output: a/forces.parquet: disk full".into())
        );
        assert_eq!(m.experiment(), Some("janssen"));
        assert_eq!(m.overrides, ["seed=2"]);
        assert_eq!(m.rest["device"], "cpu (2 threads)");
        assert_eq!(serde_json::to_value(&m).unwrap(), j);
        std::fs::write(dir.path().join(MANIFEST), "{").unwrap();
        let e = Manifest::read(dir.path()).unwrap_err();
        assert!(e.contains("manifest.json"), "{e}");
    }

    #[test]
    fn statuses_read_back_as_written() {
        for s in [
            RunStatus::Running,
            RunStatus::Completed,
            RunStatus::Interrupted,
            RunStatus::Failed("hook: x".into()),
        ] {
            assert_eq!(RunStatus::parse(&s.to_string()), s);
        }
        assert_eq!(RunStatus::parse("weird"), RunStatus::Failed("weird".into()));
    }
}
