//! [`ParquetSink`]: the run driver's sink, collecting measurements into the tables of
//! docs/outputs.md and re-writing them every few seconds while a run goes.

use crate::dump::lammps_dump;
use crate::summary::summary_table;
use crate::table::{Col, Constant, Kind, Table, Value};
use crate::{OutputError, write_atomic};
use silo_dem::Result;
use silo_dem::backend::Backend;
use silo_dem::measure::Observation;
use silo_dem::run::{RunStatus, Sink, Summary};
use silo_plan::{Plan, ProbeKind};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Key of an averaged row: (stage, wall or column, bin or row, unused).
type AccumKey = (String, u32, u32, u32);

/// Running means per key, for averaged fields (wall profiles, stress cells): up to four
/// summed components and the sample count.
#[derive(Default, Clone)]
struct Accum {
    sums: BTreeMap<AccumKey, ([f64; 4], u64)>,
}

/// The sweep coordinates of `plan` as constant columns (docs/outputs.md, "Sweep axes").
pub fn axis_constants(plan: &Plan) -> Vec<Constant> {
    plan.point
        .iter()
        .enumerate()
        .map(|(k, (key, v))| {
            let meta = plan.point_meta.get(k).cloned().unwrap_or_default();
            Constant {
                name: Plan::axis_column(key),
                unit: meta.unit,
                value: if Plan::axis_is_count(key) && *v >= 0.0 {
                    Value::U64(*v as u64)
                } else if meta.integer {
                    Value::OptI64(Some(*v as i64))
                } else {
                    Value::F64(*v)
                },
            }
        })
        .collect()
}

/// Collects a run's measurements into Parquet tables in `dir`.
pub struct ParquetSink {
    dir: PathBuf,
    plan: Plan,
    width: f64,
    axes: Vec<Constant>,
    forces: Table,
    wall_contacts: Table,
    order: Table,
    events: Table,
    profile: Accum,
    profile_bin: BTreeMap<String, f64>,
    stress: Accum,
    stress_geom: BTreeMap<String, (f64, f64)>,
    last_flush: Instant,
    flush_every: Duration,
    /// The periodic write in flight ([`ParquetSink::flush_behind`]), if any.
    writing: Option<std::thread::JoinHandle<std::result::Result<(), OutputError>>>,
    snapshots: u64,
    /// Extra manifest fields (backend, device, times…), filled by the caller.
    pub manifest: serde_json::Map<String, serde_json::Value>,
}

const FORCES: &[(&str, &str, Kind)] = &[
    ("step", "", Kind::U64),
    ("time", "s", Kind::F64),
    ("stage", "", Kind::Str),
    ("base_normal", "dyn", Kind::F64),
    ("base_tangential", "dyn", Kind::F64),
    ("left_normal", "dyn", Kind::F64),
    ("left_tangential", "dyn", Kind::F64),
    ("right_normal", "dyn", Kind::F64),
    ("right_tangential", "dyn", Kind::F64),
    ("kinetic_energy", "erg", Kind::F64),
    ("base_z", "cm", Kind::F64),
    ("column_height", "cm", Kind::F64),
];

const WALL_FORCES: &[(&str, &str, Kind)] = &[
    ("step", "", Kind::U64),
    ("stage", "", Kind::Str),
    ("wall", "", Kind::Str),
    ("position", "cm", Kind::F64),
    ("normal", "dyn", Kind::F64),
    ("tangential", "dyn", Kind::F64),
];

const ORDER: &[(&str, &str, Kind)] = &[
    ("step", "", Kind::U64),
    ("stage", "", Kind::Str),
    ("psi6_global", "", Kind::F64),
    ("psi6_local", "", Kind::F64),
    ("contacts", "", Kind::U64),
];

const EVENTS: &[(&str, &str, Kind)] = &[
    ("step", "", Kind::U64),
    ("stage", "", Kind::Str),
    ("name", "", Kind::Str),
    ("value", "", Kind::F64),
];

const PROFILE: &[(&str, &str, Kind)] = &[
    ("stage", "", Kind::Str),
    ("wall", "", Kind::Str),
    ("bin", "", Kind::U32),
    ("z_low", "cm", Kind::F64),
    ("z_high", "cm", Kind::F64),
    ("normal_stress", "dyn/cm", Kind::F64),
    ("tangential_stress", "dyn/cm", Kind::F64),
    ("samples", "", Kind::U64),
];

const STRESS: &[(&str, &str, Kind)] = &[
    ("stage", "", Kind::Str),
    ("i", "", Kind::U32),
    ("j", "", Kind::U32),
    ("x", "cm", Kind::F64),
    ("z", "cm", Kind::F64),
    ("sxx", "dyn/cm", Kind::F64),
    ("sxz", "dyn/cm", Kind::F64),
    ("szx", "dyn/cm", Kind::F64),
    ("szz", "dyn/cm", Kind::F64),
    ("samples", "", Kind::U64),
];

impl ParquetSink {
    /// A sink writing into `dir` (created if missing) for `plan`.
    pub fn new(dir: &Path, plan: &Plan) -> Result<ParquetSink> {
        std::fs::create_dir_all(dir).map_err(|source| OutputError::CreateDir {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut manifest = serde_json::Map::new();
        manifest.insert(
            "plan".into(),
            serde_json::to_value(plan).map_err(|source| OutputError::Json {
                what: "plan",
                source,
            })?,
        );
        manifest.insert("seed".into(), plan.seed.into());
        manifest.insert("silo_version".into(), env!("CARGO_PKG_VERSION").into());
        let axes = axis_constants(plan);
        let table = |name: &str, spec| Table::new(name, spec).with_constants(&axes);
        Ok(ParquetSink {
            dir: dir.to_path_buf(),
            plan: plan.clone(),
            width: plan.silo.width,
            forces: table("forces", FORCES),
            wall_contacts: table("wall_forces", WALL_FORCES),
            order: table("order", ORDER),
            events: table("events", EVENTS),
            axes,
            profile: Accum::default(),
            profile_bin: BTreeMap::new(),
            stress: Accum::default(),
            stress_geom: BTreeMap::new(),
            last_flush: Instant::now(),
            flush_every: Duration::from_secs(10),
            writing: None,
            snapshots: 0,
            manifest,
        })
    }

    /// The output folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes every table and the manifest now (atomically), after the periodic write in
    /// flight, if any (whose error, if it failed, this one reports).
    pub fn flush(&mut self, status: &RunStatus) -> Result<()> {
        let written = self.wait_behind().and_then(|_| self.write_tables());
        // A table that cannot be written fails the run; the manifest (small) still says so.
        let status = match &written {
            Err(e) if !status.is_failed() => RunStatus::Failed(silo_dem::report(e)),
            _ => status.clone(),
        };
        self.manifest
            .insert("status".into(), status.to_string().into());
        let manifest = write_manifest(&self.dir, &self.manifest);
        self.last_flush = Instant::now();
        written?;
        Ok(manifest?)
    }

    /// The periodic rewrite of a running point's tables and manifest, written and synced by a
    /// thread of its own while the run goes on: syncing a file waits on the disk for
    /// milliseconds, and in an ensemble every point waits for the slowest. The tables are
    /// copied here, as they are now; one such write is in flight at a time, and the next
    /// write, [`ParquetSink::flush`] and the sink's drop wait for it first (the next write or
    /// flush returns its error, failing the run there). Each file is replaced atomically, so a
    /// crash meanwhile leaves every table whole, as of this write or the one before.
    pub fn flush_behind(&mut self) -> Result<()> {
        self.wait_behind()?;
        let tables = self.tables_now()?;
        let mut manifest = self.manifest.clone();
        manifest.insert("status".into(), RunStatus::Running.to_string().into());
        let dir = self.dir.clone();
        let write = move || -> std::result::Result<(), OutputError> {
            write_parquet(&dir, &tables)?;
            write_manifest(&dir, &manifest)
        };
        let handle = std::thread::Builder::new()
            .name("tables".into())
            .spawn(write)
            .map_err(|source| OutputError::Write {
                path: self.dir.clone(),
                bytes: 0,
                source,
            })?;
        self.writing = Some(handle);
        self.last_flush = Instant::now();
        Ok(())
    }

    /// Waits for the periodic write in flight, if any: its error, if it failed.
    fn wait_behind(&mut self) -> std::result::Result<(), OutputError> {
        match self.writing.take().map(|h| h.join()) {
            None | Some(Ok(Ok(()))) => Ok(()),
            Some(Ok(Err(e))) => Err(e),
            Some(Err(_)) => Err(OutputError::Write {
                path: self.dir.clone(),
                bytes: 0,
                source: std::io::Error::other(
                    "the thread writing the tables stopped before it finished",
                ),
            }),
        }
    }

    /// Every table as it is now (the four appended ones copied, the two averaged ones built).
    fn tables_now(&self) -> std::result::Result<[Table; 6], OutputError> {
        Ok([
            self.forces.clone(),
            self.wall_contacts.clone(),
            self.order.clone(),
            self.events.clone(),
            self.profile_table()?,
            self.stress_table()?,
        ])
    }

    fn write_tables(&self) -> std::result::Result<(), OutputError> {
        let (profile, stress) = (self.profile_table()?, self.stress_table()?);
        write_parquet(
            &self.dir,
            [
                &self.forces,
                &self.wall_contacts,
                &self.order,
                &self.events,
                &profile,
                &stress,
            ],
        )
    }

    fn profile_table(&self) -> std::result::Result<Table, OutputError> {
        let mut t = Table::new("wall_profile", PROFILE).with_constants(&self.axes);
        for ((stage, wall, bin, _), (s, n)) in &self.profile.sums {
            let h = self.profile_bin.get(stage).copied().unwrap_or(1.0);
            let n = *n;
            t.push(vec![
                ("stage", stage.as_str().into()),
                ("wall", if *wall == 0 { "left" } else { "right" }.into()),
                ("bin", (*bin).into()),
                ("z_low", (*bin as f64 * h).into()),
                ("z_high", ((*bin + 1) as f64 * h).into()),
                ("normal_stress", (s[0] / n as f64).into()),
                ("tangential_stress", (s[1] / n as f64).into()),
                ("samples", n.into()),
            ])?;
        }
        Ok(t)
    }

    fn stress_table(&self) -> std::result::Result<Table, OutputError> {
        let mut t = Table::new("stress_field", STRESS).with_constants(&self.axes);
        for ((stage, i, j, _), (s, n)) in &self.stress.sums {
            let (h, _) = self.stress_geom.get(stage).copied().unwrap_or((1.0, 0.0));
            let m = *n as f64;
            t.push(vec![
                ("stage", stage.as_str().into()),
                ("i", (*i).into()),
                ("j", (*j).into()),
                ("x", ((*i as f64 + 0.5) * h).into()),
                ("z", ((*j as f64 + 0.5) * h).into()),
                ("sxx", (s[0] / m).into()),
                ("sxz", (s[1] / m).into()),
                ("szx", (s[2] / m).into()),
                ("szz", (s[3] / m).into()),
                ("samples", (*n).into()),
            ])?;
        }
        Ok(t)
    }

    fn snapshot(&mut self, obs: &Observation, backend: &dyn Backend) -> Result<()> {
        let s = backend.download()?;
        let text = lammps_dump(obs.time, obs.step, self.width, obs.base_z, &s.grains);
        let path = self
            .dir
            .join("snapshots")
            .join(format!("step_{:012}.dump", obs.step));
        write_atomic(&path, text.as_bytes())?;
        self.snapshots += 1;
        Ok(())
    }

    fn tables_mut(&mut self) -> [&mut Table; 4] {
        [
            &mut self.forces,
            &mut self.wall_contacts,
            &mut self.order,
            &mut self.events,
        ]
    }
}

/// The checkpointed part of a [`ParquetSink`].
#[derive(serde::Serialize, serde::Deserialize)]
struct SinkState {
    tables: Vec<Vec<Col>>,
    profile: Vec<(AccumKey, ([f64; 4], u64))>,
    profile_bin: Vec<(String, f64)>,
    stress: Vec<(AccumKey, ([f64; 4], u64))>,
    stress_geom: Vec<(String, (f64, f64))>,
    snapshots: u64,
}

impl ParquetSink {
    /// Restores what [`Sink::save_state`] saved (for `silo run --resume`).
    pub fn load_state(&mut self, json: &str) -> Result<()> {
        let st: SinkState = serde_json::from_str(json)
            .map_err(|e| OutputError::State(format!("not this version's sink state: {e}")))?;
        if st.tables.len() != 4 {
            return Err(
                OutputError::State(format!("{} tables, expected 4", st.tables.len())).into(),
            );
        }
        for (t, cols) in self.tables_mut().into_iter().zip(st.tables) {
            t.restore(cols)?;
        }
        self.profile.sums = st.profile.into_iter().collect();
        self.profile_bin = st.profile_bin.into_iter().collect();
        self.stress.sums = st.stress.into_iter().collect();
        self.stress_geom = st.stress_geom.into_iter().collect();
        self.snapshots = st.snapshots;
        Ok(())
    }
}

/// Each table as `dir/NAME.parquet`, atomically.
fn write_parquet<'a>(
    dir: &Path,
    tables: impl IntoIterator<Item = &'a Table>,
) -> std::result::Result<(), OutputError> {
    for t in tables {
        write_atomic(&dir.join(format!("{}.parquet", t.name())), &t.to_parquet()?)?;
    }
    Ok(())
}

/// The manifest as `dir/manifest.json`, atomically.
fn write_manifest(
    dir: &Path,
    manifest: &serde_json::Map<String, serde_json::Value>,
) -> std::result::Result<(), OutputError> {
    let m = serde_json::to_vec_pretty(manifest).map_err(|source| OutputError::Json {
        what: "manifest",
        source,
    })?;
    write_atomic(&dir.join("manifest.json"), &m)
}

impl Drop for ParquetSink {
    /// A periodic write still in flight is finished, never cut off by the process's end.
    fn drop(&mut self) {
        let _ = self.wait_behind();
    }
}

impl Sink for ParquetSink {
    fn save_state(&self) -> Result<String> {
        let st = SinkState {
            tables: [&self.forces, &self.wall_contacts, &self.order, &self.events]
                .iter()
                .map(|t| t.data())
                .collect(),
            profile: self
                .profile
                .sums
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect(),
            profile_bin: self
                .profile_bin
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect(),
            stress: self
                .stress
                .sums
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect(),
            stress_geom: self
                .stress_geom
                .iter()
                .map(|(k, v)| (k.clone(), *v))
                .collect(),
            snapshots: self.snapshots,
        };
        Ok(
            serde_json::to_string(&st).map_err(|source| OutputError::Json {
                what: "checkpoint (sink state)",
                source,
            })?,
        )
    }

    fn sample(
        &mut self,
        stage: &str,
        probe: &ProbeKind,
        o: &Observation,
        backend: &dyn Backend,
    ) -> Result<()> {
        match probe {
            ProbeKind::WallForces => {
                let w = &o.walls;
                self.forces.push(vec![
                    ("step", o.step.into()),
                    ("time", o.time.into()),
                    ("stage", stage.into()),
                    ("base_normal", w.base_normal.into()),
                    ("base_tangential", w.base_tangential.into()),
                    ("left_normal", w.left_normal.into()),
                    ("left_tangential", w.left_tangential.into()),
                    ("right_normal", w.right_normal.into()),
                    ("right_tangential", w.right_tangential.into()),
                    ("kinetic_energy", o.kinetic_energy.into()),
                    ("base_z", o.base_z.into()),
                    ("column_height", o.column_height.into()),
                ])?;
            }
            ProbeKind::WallProfile { bin } => {
                if let Some(p) = &o.wall_profile {
                    self.profile_bin.insert(stage.to_string(), *bin);
                    for (wall, (n, tn)) in [
                        (0u32, (&p.left_normal, &p.left_tangential)),
                        (1, (&p.right_normal, &p.right_tangential)),
                    ] {
                        for k in 0..n.len() {
                            let e = self
                                .profile
                                .sums
                                .entry((stage.to_string(), wall, k as u32, 0))
                                .or_insert(([0.0; 4], 0));
                            e.0[0] += n[k];
                            e.0[1] += tn[k];
                            e.1 += 1;
                        }
                    }
                }
            }
            ProbeKind::StressField { .. } => {
                if let Some(f) = &o.stress {
                    self.stress_geom
                        .insert(stage.to_string(), (f.cell, f.base_z));
                    for j in 0..f.rows {
                        for i in 0..f.cells_across {
                            let c = j * f.cells_across + i;
                            let e = self
                                .stress
                                .sums
                                .entry((stage.to_string(), i as u32, j as u32, 0))
                                .or_insert(([0.0; 4], 0));
                            for (k, v) in [f.sxx[c], f.sxz[c], f.szx[c], f.szz[c]]
                                .into_iter()
                                .enumerate()
                            {
                                e.0[k] += v;
                            }
                            e.1 += 1;
                        }
                    }
                }
            }
            ProbeKind::WallForceDistribution => {
                for c in o.wall_contacts.iter().flatten() {
                    self.wall_contacts.push(vec![
                        ("step", o.step.into()),
                        ("stage", stage.into()),
                        (
                            "wall",
                            ["left", "right", "base"][c.wall.min(2) as usize].into(),
                        ),
                        ("position", c.position.into()),
                        ("normal", c.normal.into()),
                        ("tangential", c.tangential.into()),
                    ])?;
                }
            }
            ProbeKind::Psi6 => {
                if let Some(p) = &o.psi6 {
                    self.order.push(vec![
                        ("step", o.step.into()),
                        ("stage", stage.into()),
                        ("psi6_global", p.global.into()),
                        ("psi6_local", p.local.into()),
                        ("contacts", (p.contacts as u64).into()),
                    ])?;
                }
            }
            ProbeKind::Snapshot => self.snapshot(o, backend)?,
        }
        if self.last_flush.elapsed() >= self.flush_every {
            self.flush_behind()?;
        }
        Ok(())
    }

    fn event(&mut self, stage: &str, step: u64, name: &str, value: f64) -> Result<()> {
        Ok(self.events.push(vec![
            ("step", step.into()),
            ("stage", stage.into()),
            ("name", name.into()),
            ("value", value.into()),
        ])?)
    }

    fn finish(&mut self, s: &Summary, _backend: &dyn Backend) -> Result<()> {
        let written = summary_table(&[(self.plan.clone(), s.clone())])
            .and_then(|t| t.to_parquet())
            .and_then(|bytes| write_atomic(&self.dir.join("summary.parquet"), &bytes));
        let mut summary = serde_json::to_value(s).map_err(|source| OutputError::Json {
            what: "summary",
            source,
        })?;
        if s.base_stress_samples == 0 {
            // No time mean to give (the table says so too).
            for k in ["base_stress", "base_stress_stderr", "base_stress_n_eff"] {
                summary[k] = serde_json::Value::Null;
            }
        }
        self.manifest.insert("summary".into(), summary);
        self.manifest
            .insert("snapshots".into(), self.snapshots.into());
        let status = match &written {
            Err(e) if !s.status.is_failed() => RunStatus::Failed(silo_dem::report(e)),
            _ => s.status.clone(),
        };
        let flushed = self.flush(&status);
        written?;
        flushed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use silo_dem::{CpuBackend, Model, ObserveRequest, init};

    fn folder(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("silo-io-sink-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// A sink for a 60-grain paper column with a few samples of every averaged and appended
    /// table taken.
    fn sampled(dir: &Path) -> ParquetSink {
        let plan = Plan::paper(60, 1);
        let mut b = CpuBackend::new(
            Model::from_plan(&plan).unwrap(),
            &init::initial_snapshot(&plan).unwrap(),
            1,
        )
        .unwrap();
        let mut sink = ParquetSink::new(dir, &plan).unwrap();
        let probes = [
            ProbeKind::WallForces,
            ProbeKind::WallProfile { bin: 1.0 },
            ProbeKind::StressField {
                cells_across: 4,
                assignment: Default::default(),
            },
            ProbeKind::WallForceDistribution,
            ProbeKind::Psi6,
        ];
        for _ in 0..3 {
            b.advance(50).unwrap();
            let o = b.observe(&ObserveRequest::everything()).unwrap();
            for p in &probes {
                sink.sample("settle", p, &o, &b).unwrap();
            }
        }
        sink
    }

    /// The periodic write behind the run writes the same files, byte for byte, as a write made
    /// at once, and is finished by the sink's drop.
    #[test]
    fn tables_written_behind_the_run_are_those_written_at_once() {
        let (behind, now) = (folder("behind"), folder("now"));
        let mut a = sampled(&behind);
        a.flush_behind().unwrap();
        drop(a);
        let mut b = sampled(&now);
        b.flush(&RunStatus::Running).unwrap();
        let names = [
            "forces",
            "wall_forces",
            "order",
            "events",
            "wall_profile",
            "stress_field",
        ];
        for f in names
            .iter()
            .map(|n| format!("{n}.parquet"))
            .chain(["manifest.json".into()])
        {
            let (x, y) = (std::fs::read(behind.join(&f)), std::fs::read(now.join(&f)));
            assert!(
                x.as_ref().is_ok_and(|x| !x.is_empty()),
                "{f} written behind"
            );
            assert_eq!(x.unwrap(), y.unwrap(), "{f}");
        }
        let _ = std::fs::remove_dir_all(&behind);
        let _ = std::fs::remove_dir_all(&now);
    }

    /// A write behind the run that fails fails the next flush, which names the file.
    #[test]
    fn a_failed_write_behind_fails_the_next_flush() {
        let d = folder("fails");
        let mut sink = sampled(&d);
        // The folder replaced by a file: nothing can be written into it.
        std::fs::remove_dir_all(&d).unwrap();
        std::fs::write(&d, b"not a folder").unwrap();
        sink.flush_behind().unwrap();
        let e = sink.flush(&RunStatus::Running).unwrap_err().to_string();
        assert!(e.contains("forces.parquet"), "{e}");
        drop(sink);
        let _ = std::fs::remove_file(&d);
    }
}
