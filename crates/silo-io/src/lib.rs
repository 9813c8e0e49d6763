//! `silo-io`: the outputs of a run. [`ParquetSink`] collects measurements into Parquet tables
//! (units in each field's metadata under the key `unit`), writes a `manifest.json`, and writes
//! snapshots in LAMMPS dump format (OVITO reads them). Every file is written atomically — to a
//! temporary name, then renamed — and tables are re-written every few seconds while a run
//! goes, so an interrupted run leaves complete, readable files with everything measured so far.

use arrow_array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;
use silo_dem::backend::Backend;
use silo_dem::measure::Observation;
use silo_dem::run::{Sink, Summary};
use silo_dem::{DemError, Result};
use silo_plan::{Plan, ProbeKind};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, fsync, rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().unwrap_or(Path::new("."));
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("out"),
        std::process::id()
    ));
    let write = || -> std::io::Result<()> {
        std::fs::create_dir_all(dir)?;
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(bytes)?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        // Never leave a temporary behind; the previous complete file (if any) stays.
        let _ = std::fs::remove_file(&tmp);
        std::io::Error::new(
            e.kind(),
            format!("{}: {e} (writing {} bytes)", path.display(), bytes.len()),
        )
    })
}

/// A column under construction.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
enum Col {
    F64(Vec<f64>),
    U64(Vec<u64>),
    U32(Vec<u32>),
    Str(Vec<String>),
}

/// A table: named columns with units, appended row by row.
struct Table {
    name: &'static str,
    cols: Vec<(&'static str, &'static str, Col)>,
}

impl Table {
    fn new(name: &'static str, spec: &[(&'static str, &'static str, char)]) -> Table {
        let cols = spec
            .iter()
            .map(|&(n, u, t)| {
                let c = match t {
                    'f' => Col::F64(Vec::new()),
                    'u' => Col::U64(Vec::new()),
                    'i' => Col::U32(Vec::new()),
                    _ => Col::Str(Vec::new()),
                };
                (n, u, c)
            })
            .collect();
        Table { name, cols }
    }

    fn f(&mut self, k: usize, v: f64) {
        if let Col::F64(c) = &mut self.cols[k].2 {
            c.push(v)
        }
    }
    fn u(&mut self, k: usize, v: u64) {
        if let Col::U64(c) = &mut self.cols[k].2 {
            c.push(v)
        }
    }
    fn i(&mut self, k: usize, v: u32) {
        if let Col::U32(c) = &mut self.cols[k].2 {
            c.push(v)
        }
    }
    fn s(&mut self, k: usize, v: &str) {
        if let Col::Str(c) = &mut self.cols[k].2 {
            c.push(v.to_string())
        }
    }

    fn batch(&self) -> std::result::Result<RecordBatch, String> {
        let fields: Vec<Field> = self
            .cols
            .iter()
            .map(|(n, u, c)| {
                let t = match c {
                    Col::F64(_) => DataType::Float64,
                    Col::U64(_) => DataType::UInt64,
                    Col::U32(_) => DataType::UInt32,
                    Col::Str(_) => DataType::Utf8,
                };
                let mut f = Field::new(*n, t, false);
                if !u.is_empty() {
                    f = f.with_metadata(HashMap::from([("unit".to_string(), u.to_string())]));
                }
                f
            })
            .collect();
        let arrays: Vec<ArrayRef> = self
            .cols
            .iter()
            .map(|(_, _, c)| -> ArrayRef {
                match c {
                    Col::F64(v) => Arc::new(Float64Array::from(v.clone())),
                    Col::U64(v) => Arc::new(UInt64Array::from(v.clone())),
                    Col::U32(v) => Arc::new(UInt32Array::from(v.clone())),
                    Col::Str(v) => Arc::new(StringArray::from(v.clone())),
                }
            })
            .collect();
        RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays).map_err(|e| e.to_string())
    }

    /// Encodes the table as a Parquet file (zstd).
    fn to_parquet(&self) -> std::result::Result<Vec<u8>, String> {
        let batch = self.batch()?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .build();
        let mut buf = Vec::new();
        let mut w = ArrowWriter::try_new(&mut buf, batch.schema(), Some(props))
            .map_err(|e| e.to_string())?;
        w.write(&batch).map_err(|e| e.to_string())?;
        w.close().map_err(|e| e.to_string())?;
        Ok(buf)
    }
}

fn io_err(what: &str, e: impl std::fmt::Display) -> DemError {
    DemError::Backend {
        backend: "output",
        message: format!("{what}: {e}"),
    }
}

/// Key of an averaged row: (stage, wall or column, bin or row, unused).
type AccumKey = (String, u32, u32, u32);

/// Running means per key, for averaged fields (wall profiles, stress cells): up to four
/// summed components and the sample count.
#[derive(Default, Clone)]
struct Accum {
    sums: BTreeMap<AccumKey, ([f64; 4], u64)>,
}

/// Collects a run's measurements into Parquet tables in `dir`.
pub struct ParquetSink {
    dir: PathBuf,
    width: f64,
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
    snapshots: u64,
    /// Extra manifest fields (backend, device, times…), filled by the caller.
    pub manifest: serde_json::Map<String, serde_json::Value>,
}

impl ParquetSink {
    /// A sink writing into `dir` (created if missing) for `plan`.
    pub fn new(dir: &Path, plan: &Plan) -> Result<ParquetSink> {
        std::fs::create_dir_all(dir)
            .map_err(|e| io_err(&format!("cannot create {}", dir.display()), e))?;
        let mut manifest = serde_json::Map::new();
        manifest.insert(
            "plan".into(),
            serde_json::to_value(plan).map_err(|e| io_err("plan", e))?,
        );
        manifest.insert("seed".into(), plan.seed.into());
        manifest.insert("silo_version".into(), env!("CARGO_PKG_VERSION").into());
        Ok(ParquetSink {
            dir: dir.to_path_buf(),
            width: plan.silo.width,
            forces: Table::new(
                "forces",
                &[
                    ("step", "", 'u'),
                    ("time", "s", 'f'),
                    ("stage", "", 's'),
                    ("base_normal", "dyn", 'f'),
                    ("base_tangential", "dyn", 'f'),
                    ("left_normal", "dyn", 'f'),
                    ("left_tangential", "dyn", 'f'),
                    ("right_normal", "dyn", 'f'),
                    ("right_tangential", "dyn", 'f'),
                    ("kinetic_energy", "erg", 'f'),
                    ("base_z", "cm", 'f'),
                    ("column_height", "cm", 'f'),
                ],
            ),
            wall_contacts: Table::new(
                "wall_forces",
                &[
                    ("step", "", 'u'),
                    ("stage", "", 's'),
                    ("wall", "", 's'),
                    ("position", "cm", 'f'),
                    ("normal", "dyn", 'f'),
                    ("tangential", "dyn", 'f'),
                ],
            ),
            order: Table::new(
                "order",
                &[
                    ("step", "", 'u'),
                    ("stage", "", 's'),
                    ("psi6_global", "", 'f'),
                    ("psi6_local", "", 'f'),
                    ("contacts", "", 'u'),
                ],
            ),
            events: Table::new(
                "events",
                &[
                    ("step", "", 'u'),
                    ("stage", "", 's'),
                    ("name", "", 's'),
                    ("value", "", 'f'),
                ],
            ),
            profile: Accum::default(),
            profile_bin: BTreeMap::new(),
            stress: Accum::default(),
            stress_geom: BTreeMap::new(),
            last_flush: Instant::now(),
            flush_every: Duration::from_secs(10),
            snapshots: 0,
            manifest,
        })
    }

    /// The output folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Writes every table and the manifest now (atomically).
    pub fn flush(&mut self, status: &str) -> Result<()> {
        let mut tables = vec![&self.forces, &self.wall_contacts, &self.order, &self.events];
        let profile = self.profile_table();
        let stress = self.stress_table();
        tables.push(&profile);
        tables.push(&stress);
        let mut failure = None;
        for t in tables {
            let written = t
                .to_parquet()
                .map_err(|e| io_err(t.name, e))
                .and_then(|bytes| {
                    write_atomic(&self.dir.join(format!("{}.parquet", t.name)), &bytes)
                        .map_err(|e| io_err(t.name, e))
                });
            if let Err(e) = written {
                failure = Some(e);
                break;
            }
        }
        // A table that cannot be written fails the run; the manifest (small) still says so.
        let status = match &failure {
            Some(e) if !status.starts_with("failed") => format!("failed: {e}"),
            _ => status.to_string(),
        };
        self.manifest.insert("status".into(), status.into());
        let m = serde_json::to_vec_pretty(&self.manifest).map_err(|e| io_err("manifest", e))?;
        let manifest = write_atomic(&self.dir.join("manifest.json"), &m);
        self.last_flush = Instant::now();
        if let Some(e) = failure {
            return Err(e);
        }
        manifest.map_err(|e| io_err("manifest", e))
    }

    fn profile_table(&self) -> Table {
        let mut t = Table::new(
            "wall_profile",
            &[
                ("stage", "", 's'),
                ("wall", "", 's'),
                ("bin", "", 'i'),
                ("z_low", "cm", 'f'),
                ("z_high", "cm", 'f'),
                ("normal_stress", "dyn/cm", 'f'),
                ("tangential_stress", "dyn/cm", 'f'),
                ("samples", "", 'u'),
            ],
        );
        for ((stage, wall, bin, _), (s, n)) in &self.profile.sums {
            let h = self.profile_bin.get(stage).copied().unwrap_or(1.0);
            t.s(0, stage);
            t.s(1, if *wall == 0 { "left" } else { "right" });
            t.i(2, *bin);
            t.f(3, *bin as f64 * h);
            t.f(4, (*bin + 1) as f64 * h);
            t.f(5, s[0] / *n as f64);
            t.f(6, s[1] / *n as f64);
            t.u(7, *n);
        }
        t
    }

    fn stress_table(&self) -> Table {
        let mut t = Table::new(
            "stress_field",
            &[
                ("stage", "", 's'),
                ("i", "", 'i'),
                ("j", "", 'i'),
                ("x", "cm", 'f'),
                ("z", "cm", 'f'),
                ("sxx", "dyn/cm", 'f'),
                ("sxz", "dyn/cm", 'f'),
                ("szx", "dyn/cm", 'f'),
                ("szz", "dyn/cm", 'f'),
                ("samples", "", 'u'),
            ],
        );
        for ((stage, i, j, _), (s, n)) in &self.stress.sums {
            let (h, _) = self.stress_geom.get(stage).copied().unwrap_or((1.0, 0.0));
            t.s(0, stage);
            t.i(1, *i);
            t.i(2, *j);
            t.f(3, (*i as f64 + 0.5) * h);
            t.f(4, (*j as f64 + 0.5) * h);
            for (k, v) in s.iter().enumerate() {
                t.f(5 + k, v / *n as f64);
            }
            t.u(9, *n);
        }
        t
    }

    fn snapshot(&mut self, obs: &Observation, backend: &dyn Backend) -> Result<()> {
        let s = backend.download()?;
        let g = &s.grains;
        let mut out = String::new();
        out += &format!(
            "ITEM: TIME\n{}\nITEM: TIMESTEP\n{}\nITEM: NUMBER OF ATOMS\n{}\n",
            obs.time,
            obs.step,
            g.len()
        );
        let zmax =
            g.z.iter()
                .zip(&g.radius)
                .map(|(z, r)| z + r)
                .fold(obs.base_z + 1.0, f64::max);
        out += &format!(
            "ITEM: BOX BOUNDS ff ff pp\n0 {}\n{} {}\n-0.5 0.5\n",
            self.width, obs.base_z, zmax
        );
        // The columns of LAMMPS `dump custom` (OVITO maps them by name): the first eleven in
        // the order silo has always written, then type (1: grain), mass and omegaz.
        out += "ITEM: ATOMS id radius x y z vx vy vz fx fy fz type mass omegaz\n";
        for i in 0..g.len() {
            // OVITO's y is our z; the out-of-plane coordinate is 0. The force is the net force
            // on the grain, m·a (contacts and gravity) [dyn].
            let (fx, fz) = (g.mass[i] * g.ax[i], g.mass[i] * g.az[i]);
            out += &format!(
                "{} {} {} {} 0 {} {} 0 {fx} {fz} 0 1 {} {}\n",
                i + 1,
                g.radius[i],
                g.x[i],
                g.z[i],
                g.vx[i],
                g.vz[i],
                g.mass[i],
                g.omega[i]
            );
        }
        let path = self
            .dir
            .join("snapshots")
            .join(format!("step_{:012}.dump", obs.step));
        write_atomic(&path, out.as_bytes()).map_err(|e| io_err("snapshot", e))?;
        self.snapshots += 1;
        Ok(())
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
        let st: SinkState =
            serde_json::from_str(json).map_err(|e| io_err("checkpoint (sink state)", e))?;
        let tables = [
            &mut self.forces,
            &mut self.wall_contacts,
            &mut self.order,
            &mut self.events,
        ];
        if st.tables.len() != tables.len() {
            return Err(io_err("checkpoint (sink state)", "wrong number of tables"));
        }
        for (t, cols) in tables.into_iter().zip(st.tables) {
            if cols.len() != t.cols.len() {
                return Err(io_err(
                    "checkpoint (sink state)",
                    format!("table {} has the wrong columns", t.name),
                ));
            }
            for (c, data) in t.cols.iter_mut().zip(cols) {
                c.2 = data;
            }
        }
        self.profile.sums = st.profile.into_iter().collect();
        self.profile_bin = st.profile_bin.into_iter().collect();
        self.stress.sums = st.stress.into_iter().collect();
        self.stress_geom = st.stress_geom.into_iter().collect();
        self.snapshots = st.snapshots;
        Ok(())
    }
}

impl Sink for ParquetSink {
    fn save_state(&self) -> Result<String> {
        let tables = [&self.forces, &self.wall_contacts, &self.order, &self.events];
        let st = SinkState {
            tables: tables
                .iter()
                .map(|t| t.cols.iter().map(|c| c.2.clone()).collect())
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
        serde_json::to_string(&st).map_err(|e| io_err("checkpoint (sink state)", e))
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
                let t = &mut self.forces;
                t.u(0, o.step);
                t.f(1, o.time);
                t.s(2, stage);
                let w = &o.walls;
                for (k, v) in [
                    w.base_normal,
                    w.base_tangential,
                    w.left_normal,
                    w.left_tangential,
                    w.right_normal,
                    w.right_tangential,
                ]
                .into_iter()
                .enumerate()
                {
                    t.f(3 + k, v);
                }
                t.f(9, o.kinetic_energy);
                t.f(10, o.base_z);
                t.f(11, o.column_height);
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
                    let t = &mut self.wall_contacts;
                    t.u(0, o.step);
                    t.s(1, stage);
                    t.s(2, ["left", "right", "base"][c.wall.min(2) as usize]);
                    t.f(3, c.position);
                    t.f(4, c.normal);
                    t.f(5, c.tangential);
                }
            }
            ProbeKind::Psi6 => {
                if let Some(p) = &o.psi6 {
                    let t = &mut self.order;
                    t.u(0, o.step);
                    t.s(1, stage);
                    t.f(2, p.global);
                    t.f(3, p.local);
                    t.u(4, p.contacts as u64);
                }
            }
            ProbeKind::Snapshot => self.snapshot(o, backend)?,
        }
        if self.last_flush.elapsed() >= self.flush_every {
            self.flush("running")?;
        }
        Ok(())
    }

    fn event(&mut self, stage: &str, step: u64, name: &str, value: f64) -> Result<()> {
        let t = &mut self.events;
        t.u(0, step);
        t.s(1, stage);
        t.s(2, name);
        t.f(3, value);
        Ok(())
    }

    fn finish(&mut self, s: &Summary, _backend: &dyn Backend) -> Result<()> {
        let table = summary_table(&[(
            self.manifest.get("plan").cloned().unwrap_or_default(),
            s.clone(),
        )]);
        let written = table
            .to_parquet()
            .map_err(|e| io_err("summary", e))
            .and_then(|bytes| {
                write_atomic(&self.dir.join("summary.parquet"), &bytes)
                    .map_err(|e| io_err("summary", e))
            });
        self.manifest.insert(
            "summary".into(),
            serde_json::to_value(s).map_err(|e| io_err("summary", e))?,
        );
        self.manifest
            .insert("snapshots".into(), self.snapshots.into());
        let status = match &written {
            Err(e) if !s.status.starts_with("failed") => format!("failed: {e}"),
            _ => s.status.clone(),
        };
        let flushed = self.flush(&status);
        written.and(flushed)
    }
}

fn summary_table(rows: &[(serde_json::Value, Summary)]) -> Table {
    let mut t = Table::new(
        "summary",
        &[
            ("experiment", "", 's'),
            ("point", "", 's'),
            ("grains", "", 'u'),
            ("width", "cm", 'f'),
            ("friction", "", 'f'),
            ("wall_friction", "", 'f'),
            ("radius_mean", "cm", 'f'),
            ("radius_half_width", "cm", 'f'),
            ("seed", "", 'u'),
            ("steps", "", 'u'),
            ("time", "s", 'f'),
            ("base_stress", "dyn/cm", 'f'),
            ("base_stress_stderr", "dyn/cm", 'f'),
            ("base_stress_samples", "", 'u'),
            ("column_height", "cm", 'f'),
            ("bulk_density", "g/cm^2", 'f'),
            ("psi6", "", 'f'),
            ("kinetic_energy", "erg", 'f'),
            ("mass", "g", 'f'),
            ("status", "", 's'),
            ("column_top", "cm", 'f'),
            ("gravity", "cm/s^2", 'f'),
            ("base_stress_n_eff", "", 'f'),
        ],
    );
    for (plan, s) in rows {
        let g = |path: &[&str]| {
            path.iter()
                .fold(plan, |v, k| &v[*k])
                .as_f64()
                .unwrap_or(f64::NAN)
        };
        t.s(0, plan["name"].as_str().unwrap_or(""));
        t.s(1, &plan["point"].to_string());
        t.u(2, s.grains as u64);
        t.f(3, g(&["silo", "width"]));
        t.f(4, g(&["grains", "friction"]));
        t.f(5, g(&["silo", "wall_friction"]));
        t.f(6, g(&["grains", "radius_mean"]));
        t.f(7, g(&["grains", "radius_half_width"]));
        t.u(8, plan["seed"].as_u64().unwrap_or(0));
        t.u(9, s.steps);
        t.f(10, s.time);
        t.f(11, s.base_stress);
        t.f(12, s.base_stress_stderr);
        t.u(13, s.base_stress_samples as u64);
        t.f(14, s.column_height);
        t.f(15, s.bulk_density);
        t.f(16, s.psi6);
        t.f(17, s.kinetic_energy);
        t.f(18, s.mass);
        t.s(19, &s.status);
        t.f(20, s.column_top);
        t.f(21, g(&["gravity"]));
        t.f(22, s.base_stress_n_eff);
    }
    t
}

/// Writes the combined `summary.parquet` of a sweep: one row per point.
pub fn write_sweep_summary(path: &Path, rows: &[(Plan, Summary)]) -> Result<()> {
    let rows: Vec<(serde_json::Value, Summary)> = rows
        .iter()
        .map(|(p, s)| (serde_json::to_value(p).unwrap_or_default(), s.clone()))
        .collect();
    write_sweep_summary_json(path, &rows)
}

/// [`write_sweep_summary`] from the plans as JSON, as each point's `manifest.json` holds them
/// (`silo collect`): the same rows give the same bytes.
pub fn write_sweep_summary_json(path: &Path, rows: &[(serde_json::Value, Summary)]) -> Result<()> {
    let bytes = summary_table(rows)
        .to_parquet()
        .map_err(|e| io_err("summary", e))?;
    write_atomic(path, &bytes).map_err(|e| io_err("summary", e))
}
