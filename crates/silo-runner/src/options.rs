//! How to run: a plain struct the command line fills from its arguments (and a Rust user by
//! hand), passed down by reference; nothing below it knows about argument parsing.

use std::path::{Path, PathBuf};

/// Where the points step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// CUDA when a GPU can be used, else the CPU (said once).
    #[default]
    Auto,
    /// The CPU (rayon threads).
    Cpu,
    /// An NVIDIA GPU; refused before anything is written when none can be used.
    Cuda,
}

/// Which GPUs a CUDA run uses (`silo run --gpus`). The driver numbers the visible devices
/// from 0: `CUDA_VISIBLE_DEVICES` (and Slurm's GPU binding, which sets it) applies first.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Gpus {
    /// Every visible GPU.
    #[default]
    All,
    /// The first N visible GPUs.
    Count(usize),
    /// These ordinals, in this order. One named twice runs two ensembles on that card at once
    /// (as if it were two devices: how the multi-device path is tested on one card).
    List(Vec<usize>),
}

impl Gpus {
    /// `--gpus` syntax: `N` (the first N GPUs) or ordinals with commas, `0,2` (a single ordinal
    /// alone: `1,`).
    pub fn parse(s: &str) -> Result<Gpus, String> {
        let s = s.trim();
        let bad = |why: String| {
            Err(format!(
                "--gpus {s:?}: {why} (give a count, e.g. --gpus 4, or device ordinals with commas, e.g. --gpus 0,2; a single device: --gpus 1,)"
            ))
        };
        if s == "all" {
            return Ok(Gpus::All);
        }
        if !s.contains(',') {
            return match s.parse::<usize>() {
                Ok(0) => bad("a run needs at least one GPU".into()),
                Ok(n) => Ok(Gpus::Count(n)),
                Err(_) => bad("not a number".into()),
            };
        }
        let mut list = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            match part.parse::<usize>() {
                Ok(k) => list.push(k),
                Err(_) => return bad(format!("{part:?} is not a device ordinal")),
            }
        }
        if list.is_empty() {
            return bad("no device named".into());
        }
        Ok(Gpus::List(list))
    }

    /// The ordinals to use when `visible` devices are visible, or why not.
    pub fn resolve(&self, visible: usize) -> Result<Vec<usize>, String> {
        let seen = match visible {
            1 => "1 GPU is visible".to_string(),
            n => format!("{n} GPUs are visible"),
        };
        match self {
            Gpus::All if visible == 0 => Err("no GPU is visible".into()),
            Gpus::All => Ok((0..visible).collect()),
            Gpus::Count(n) if *n > visible => Err(format!(
                "--gpus {n} asks for {n} GPUs but {seen} (CUDA_VISIBLE_DEVICES applies)"
            )),
            Gpus::Count(n) => Ok((0..*n).collect()),
            Gpus::List(l) => match l.iter().find(|&&k| k >= visible) {
                Some(k) => Err(format!(
                    "--gpus names GPU {k} but {seen}, numbered from 0 (CUDA_VISIBLE_DEVICES applies)"
                )),
                None => Ok(l.clone()),
            },
        }
    }
}

/// Options of one run of an experiment file (`silo run`'s, one for one).
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output root; the experiment goes to `OUT/<experiment>` (default `results/`).
    pub out: Option<PathBuf>,
    /// Where the points step.
    pub backend: Backend,
    /// CPU threads (0: all cores; more than the cores: the cores, with a warning).
    pub threads: usize,
    /// Only these sweep points, in `--points` syntax (`K`, `A..B`, `A..=B`, comma-separated).
    /// A slice writes only its points' folders, never the sweep's `summary.parquet`.
    pub points: Option<String>,
    /// Only this experiment of the file.
    pub experiment: Option<String>,
    /// Continue from the checkpoints in the output folder.
    pub resume: bool,
    /// Steps between checkpoints (0: none).
    pub checkpoint_every: u64,
    /// Sweep points stepped together as one ensemble (0: automatic, 1: one at a time).
    pub ensemble: usize,
    /// `KEY=VALUE` overrides, checked like the file itself and recorded in each manifest.
    pub sets: Vec<String>,
    /// The GPUs a CUDA run spreads its points over (default: every visible one).
    pub gpus: Gpus,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            out: None,
            backend: Backend::Auto,
            threads: 0,
            points: None,
            experiment: None,
            resume: false,
            checkpoint_every: 200_000,
            ensemble: 0,
            sets: Vec::new(),
            gpus: Gpus::All,
        }
    }
}

impl RunOptions {
    /// The output root (`out`, else `results`).
    pub fn out_root(&self) -> PathBuf {
        self.out
            .clone()
            .unwrap_or_else(|| Path::new("results").to_path_buf())
    }
}

#[cfg(test)]
mod tests {
    use super::Gpus;

    #[test]
    fn gpus_parse_and_resolve() {
        assert_eq!(Gpus::parse("4"), Ok(Gpus::Count(4)));
        assert_eq!(Gpus::parse("all"), Ok(Gpus::All));
        assert_eq!(Gpus::parse("0,2"), Ok(Gpus::List(vec![0, 2])));
        assert_eq!(Gpus::parse(" 1, "), Ok(Gpus::List(vec![1])));
        for bad in ["0", "", "x", "1,a", ",", "-1"] {
            let e = Gpus::parse(bad).unwrap_err();
            assert!(
                e.contains("--gpus") && e.contains("e.g. --gpus 0,2"),
                "{bad}: {e}"
            );
        }
        assert_eq!(Gpus::All.resolve(3), Ok(vec![0, 1, 2]));
        assert!(Gpus::All.resolve(0).is_err());
        assert_eq!(Gpus::Count(2).resolve(8), Ok(vec![0, 1]));
        let e = Gpus::Count(4).resolve(1).unwrap_err();
        assert!(e.contains("4 GPUs but 1 GPU is visible"), "{e}");
        assert_eq!(Gpus::List(vec![0, 0]).resolve(1), Ok(vec![0, 0]));
        let e = Gpus::List(vec![0, 2]).resolve(2).unwrap_err();
        assert!(e.contains("GPU 2 but 2 GPUs are visible"), "{e}");
    }
}
