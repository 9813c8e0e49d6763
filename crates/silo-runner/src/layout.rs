//! The results layout: `OUT/<experiment>/` holds one point's files when the experiment has one
//! point, else `point_0000/`, `point_0001/` … and the sweep's `summary.parquet`, `run.log`,
//! `submit.json` (docs/outputs.md).

use crate::manifest::MANIFEST;
use std::path::{Path, PathBuf};

/// The record `silo submit` keeps in the experiment's folder.
pub const RECORD: &str = "submit.json";

/// Folder of point `k` of an experiment of `n` points rooted at `root`.
pub fn point_dir(root: &Path, n: usize, k: usize) -> PathBuf {
    if n == 1 {
        root.to_path_buf()
    } else {
        root.join(format!("point_{k:04}"))
    }
}

/// Whether `dir` is an experiment's results folder: it has a submit record, a manifest, or a
/// `point_*` folder with one.
pub fn is_experiment(dir: &Path) -> bool {
    dir.join(RECORD).exists()
        || dir.join(MANIFEST).exists()
        || std::fs::read_dir(dir).is_ok_and(|r| {
            r.filter_map(|e| e.ok()).any(|e| {
                e.file_name().to_string_lossy().starts_with("point_")
                    && e.path().join(MANIFEST).exists()
            })
        })
}

/// An experiment's folder from a path that is one, or an output folder holding one.
pub fn experiment_root(dir: &Path) -> Result<PathBuf, String> {
    if !dir.is_dir() {
        return Err(format!("no such folder: {}", dir.display()));
    }
    if is_experiment(dir) {
        return Ok(dir.to_path_buf());
    }
    let subs: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| format!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && is_experiment(p))
        .collect();
    match subs.len() {
        1 => Ok(subs[0].clone()),
        0 => Err(format!(
            "{} holds no silo results (no {RECORD}, manifest.json or point_*/manifest.json)",
            dir.display()
        )),
        _ => Err(format!(
            "{} holds several experiments; name one: {}",
            dir.display(),
            subs.iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )),
    }
}

/// The `point_*` folders of an experiment's folder, sorted.
pub fn point_dirs(root: &Path) -> Result<Vec<PathBuf>, String> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| format!("{}: {e}", root.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("point_"))
        })
        .collect();
    dirs.sort();
    Ok(dirs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_point_is_the_experiment_folder_and_many_are_numbered() {
        let r = Path::new("out/janssen");
        assert_eq!(point_dir(r, 1, 0), r);
        assert_eq!(point_dir(r, 12, 3), r.join("point_0003"));
        let d = tempfile::tempdir().unwrap();
        let e = d.path().join("janssen");
        std::fs::create_dir_all(e.join("point_0001")).unwrap();
        assert!(experiment_root(d.path()).is_err(), "nothing written yet");
        std::fs::write(e.join("point_0001").join(MANIFEST), "{}").unwrap();
        assert_eq!(experiment_root(d.path()).unwrap(), e);
        assert_eq!(experiment_root(&e).unwrap(), e);
        assert_eq!(point_dirs(&e).unwrap(), [e.join("point_0001")]);
    }
}
