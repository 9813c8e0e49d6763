//! `summary.parquet`: one row per run (a point, or every point of a sweep), from the typed
//! [`Plan`] and [`Summary`] of each (docs/outputs.md).

use crate::table::{Kind, Table, Value};
use crate::{OutputError, write_atomic};
use silo_dem::run::Summary;
use silo_plan::Plan;
use std::path::Path;

/// The fixed columns, in file order.
const COLUMNS: &[(&str, &str, Kind)] = &[
    ("experiment", "", Kind::Str),
    ("point", "", Kind::Str),
    ("grains", "", Kind::U64),
    ("width", "cm", Kind::F64),
    ("friction", "", Kind::F64),
    ("wall_friction", "", Kind::F64),
    ("radius_mean", "cm", Kind::F64),
    ("radius_half_width", "cm", Kind::F64),
    ("seed", "", Kind::U64),
    ("steps", "", Kind::U64),
    ("time", "s", Kind::F64),
    ("base_stress", "dyn/cm", Kind::OptF64),
    ("base_stress_stderr", "dyn/cm", Kind::OptF64),
    ("base_stress_samples", "", Kind::U64),
    ("column_height", "cm", Kind::OptF64),
    ("bulk_density", "g/cm^2", Kind::OptF64),
    ("psi6", "", Kind::OptF64),
    ("kinetic_energy", "erg", Kind::OptF64),
    ("mass", "g", Kind::F64),
    ("status", "", Kind::Str),
    ("column_top", "cm", Kind::OptF64),
    ("gravity", "cm/s^2", Kind::F64),
    ("base_stress_n_eff", "", Kind::OptF64),
];

/// A measured value, or null where it is not a number (a run that failed).
fn measured(v: f64) -> Value {
    Value::OptF64(v.is_finite().then_some(v))
}

/// The sweep axes of `rows`, in order of first appearance: (key, column, unit, integer).
fn axes(rows: &[(Plan, Summary)]) -> Vec<(String, String, String, bool)> {
    let mut out: Vec<(String, String, String, bool)> = Vec::new();
    for (p, _) in rows {
        for (k, (key, _)) in p.point.iter().enumerate() {
            // An axis the summary has a column of (`seed`, `grains`, `friction`, `width`…) is
            // that column, with the same value.
            if Plan::axis_is_summary_column(key) || out.iter().any(|a| a.0 == *key) {
                continue;
            }
            let mut col = Plan::axis_column(key);
            if COLUMNS.iter().any(|c| c.0 == col) {
                col = format!("axis_{col}");
            }
            let meta = p.point_meta.get(k).cloned().unwrap_or_default();
            out.push((key.clone(), col, meta.unit, meta.integer));
        }
    }
    out
}

/// The summary table of `rows`: the fixed columns, then one typed column per sweep axis (its
/// value in CGS; null on a row whose plan has no such axis). σ_zz and its error are null
/// without `wall_forces` samples; a measured value that is not finite is null.
pub fn summary_table(rows: &[(Plan, Summary)]) -> Result<Table, OutputError> {
    let axes = axes(rows);
    let mut spec: Vec<(&str, &str, Kind)> = COLUMNS.to_vec();
    for (_, col, unit, int) in &axes {
        spec.push((col, unit, if *int { Kind::OptI64 } else { Kind::OptF64 }));
    }
    let mut t = Table::new("summary", &spec);
    for (p, s) in rows {
        let sampled = s.base_stress_samples > 0;
        let stat = |v: f64| {
            if sampled {
                measured(v)
            } else {
                Value::OptF64(None)
            }
        };
        let point = serde_json::to_string(&p.point).map_err(|source| OutputError::Json {
            what: "summary point",
            source,
        })?;
        let mut row: Vec<(&str, Value)> = vec![
            ("experiment", p.name.as_str().into()),
            ("point", Value::Str(point)),
            ("grains", (s.grains as u64).into()),
            ("width", p.silo.width.into()),
            ("friction", p.grains.friction.into()),
            ("wall_friction", p.silo.wall_friction.into()),
            ("radius_mean", p.grains.radius_mean.into()),
            ("radius_half_width", p.grains.radius_half_width.into()),
            ("seed", p.seed.into()),
            ("steps", s.steps.into()),
            ("time", s.time.into()),
            ("base_stress", stat(s.base_stress)),
            ("base_stress_stderr", stat(s.base_stress_stderr)),
            ("base_stress_samples", (s.base_stress_samples as u64).into()),
            ("column_height", measured(s.column_height)),
            ("bulk_density", measured(s.bulk_density)),
            ("psi6", measured(s.psi6)),
            ("kinetic_energy", measured(s.kinetic_energy)),
            ("mass", s.mass.into()),
            ("status", Value::Str(s.status.to_string())),
            ("column_top", measured(s.column_top)),
            ("gravity", p.gravity.into()),
            ("base_stress_n_eff", stat(s.base_stress_n_eff)),
        ];
        for (key, col, _, int) in &axes {
            let v = p.point.iter().find(|(k, _)| k == key).map(|(_, v)| *v);
            row.push((
                col.as_str(),
                if *int {
                    Value::OptI64(v.map(|v| v as i64))
                } else {
                    Value::OptF64(v)
                },
            ));
        }
        t.push(row)?;
    }
    Ok(t)
}

/// Writes the combined `summary.parquet` of a sweep: one row per point.
pub fn write_sweep_summary(path: &Path, rows: &[(Plan, Summary)]) -> Result<(), OutputError> {
    write_atomic(path, &summary_table(rows)?.to_parquet()?)
}

/// [`write_sweep_summary`] from the plans as JSON, as each point's `manifest.json` holds them
/// (`silo collect`): read into [`Plan`]s first, so the same runs give the same bytes.
pub fn write_sweep_summary_json(
    path: &Path,
    rows: &[(serde_json::Value, Summary)],
) -> Result<(), OutputError> {
    let rows = rows
        .iter()
        .map(|(p, s)| {
            serde_json::from_value::<Plan>(p.clone())
                .map(|p| (p, s.clone()))
                .map_err(|e| {
                    OutputError::Manifest(format!(
                        "a manifest's plan is not a plan of this silo version: {e}"
                    ))
                })
        })
        .collect::<Result<Vec<_>, _>>()?;
    write_sweep_summary(path, &rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow_array::{Array, Float64Array, Int64Array};
    use silo_plan::AxisMeta;

    fn point(count: usize, mu: f64, seed: u64) -> Plan {
        let mut p = Plan::paper(count, seed);
        p.name = "x".into();
        p.grains.friction = mu;
        p.point = vec![
            ("grains.count".into(), count as f64),
            ("grains.friction".into(), mu),
            ("seed".into(), seed as f64),
            ("mu_w_ratio".into(), 2.0),
            ("status".into(), 1.5),
        ];
        let int = |integer| AxisMeta {
            unit: String::new(),
            integer,
        };
        p.point_meta = vec![int(true), int(false), int(true), int(true), int(false)];
        p
    }

    fn col<'a, T: 'static>(b: &'a arrow_array::RecordBatch, name: &str) -> &'a T {
        b.column_by_name(name)
            .unwrap_or_else(|| panic!("no column {name}"))
            .as_any()
            .downcast_ref::<T>()
            .unwrap_or_else(|| panic!("column {name} has another type"))
    }

    #[test]
    fn one_typed_column_per_axis_and_nulls_where_nothing_was_measured() {
        let sampled = Summary {
            base_stress: 100.0,
            base_stress_stderr: 2.0,
            base_stress_samples: 50,
            base_stress_n_eff: 4.0,
            column_height: 10.0,
            kinetic_energy: f64::NAN,
            status: silo_dem::RunStatus::Completed,
            ..Summary::default()
        };
        let unsampled = Summary {
            base_stress: 81471.0,
            base_stress_samples: 0,
            status: silo_dem::RunStatus::Interrupted,
            ..sampled.clone()
        };
        let rows = vec![
            (point(200, 0.4, 1), sampled),
            (point(400, 0.6, 2), unsampled),
        ];
        let t = summary_table(&rows).unwrap();
        let names = t.column_names();
        assert_eq!(&names[names.len() - 2..], ["mu_w_ratio", "axis_status"]);
        for c in ["seed", "grains", "friction"] {
            assert_eq!(
                names.iter().filter(|n| *n == c).count(),
                1,
                "{c} is not repeated"
            );
        }
        let b = t.batch().unwrap();
        assert_eq!(col::<Float64Array>(&b, "friction").values(), &[0.4, 0.6]);
        assert_eq!(col::<Int64Array>(&b, "mu_w_ratio").values(), &[2, 2]);
        let s = col::<Float64Array>(&b, "base_stress");
        assert!(
            s.value(0) == 100.0 && s.is_null(1),
            "no samples: null, not the last value"
        );
        assert!(col::<Float64Array>(&b, "base_stress_stderr").is_null(1));
        assert!(col::<Float64Array>(&b, "base_stress_n_eff").is_null(1));
        assert!(
            col::<Float64Array>(&b, "kinetic_energy").is_null(0),
            "NaN is null"
        );
        // The JSON path (silo collect) gives the same bytes.
        let json: Vec<_> = rows
            .iter()
            .map(|(p, s)| (serde_json::to_value(p).unwrap(), s.clone()))
            .collect();
        let dir = std::env::temp_dir().join(format!("silo-io-summary-{}", std::process::id()));
        write_sweep_summary(&dir.join("a.parquet"), &rows).unwrap();
        write_sweep_summary_json(&dir.join("b.parquet"), &json).unwrap();
        assert_eq!(
            std::fs::read(dir.join("a.parquet")).unwrap(),
            std::fs::read(dir.join("b.parquet")).unwrap()
        );
        // A manifest whose plan is not a plan is an error, not a row of zeros.
        let bad = vec![(serde_json::json!({"name": "x"}), Summary::default())];
        assert!(matches!(
            write_sweep_summary_json(&dir.join("c.parquet"), &bad),
            Err(OutputError::Manifest(_))
        ));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
