//! The memory refusal: a point this machine cannot hold is refused before anything runs (the
//! kernel's OOM killer would end the whole sweep mid-run, without a word in the run's files).

use crate::points::parse_points;
use std::path::Path;

/// Memory this process may use [bytes] and where that figure comes from: physical memory and
/// swap (`/proc/meminfo`), or its control group's limit when lower (cgroup v2 `memory.max`, v1
/// `memory.limit_in_bytes`, of its group or any group above it, as under Slurm or in a
/// container). None where neither can be read.
pub fn memory_limit() -> Option<(f64, String)> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok();
    let mut best = meminfo
        .as_deref()
        .and_then(meminfo_bytes)
        .map(|b| (b, "memory and swap, /proc/meminfo".to_string()));
    let cgroup = std::fs::read_to_string("/proc/self/cgroup").unwrap_or_default();
    for (root, path, file) in cgroup_memory_files(&cgroup) {
        // The limit may sit on an ancestor (Slurm: on the job, above the step and the task).
        let own = Path::new(root).join(path.trim_start_matches('/'));
        for dir in own.ancestors().take_while(|d| d.starts_with(root)) {
            let f = dir.join(file);
            if let Some(max) = std::fs::read_to_string(&f)
                .ok()
                .as_deref()
                .and_then(cgroup_max)
                && best.as_ref().is_none_or(|(b, _)| max < *b)
            {
                best = Some((max, format!("its control group's limit, {}", f.display())));
            }
        }
    }
    best
}

/// MemTotal + SwapTotal of a `/proc/meminfo` text [bytes].
fn meminfo_bytes(text: &str) -> Option<f64> {
    let field = |name: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(':'))
            .and_then(|v| v.trim().strip_suffix("kB")?.trim().parse::<f64>().ok())
    };
    Some((field("MemTotal")? + field("SwapTotal").unwrap_or(0.0)) * 1024.0)
}

/// From `/proc/self/cgroup`: (hierarchy root, group path, limit file) for the cgroup v2 group
/// (`0::PATH`) and the v1 memory controller's group (`N:memory:PATH`, or a list naming memory).
fn cgroup_memory_files(text: &str) -> Vec<(&'static str, &str, &'static str)> {
    let mut out = Vec::new();
    for l in text.lines() {
        if let Some(p) = l.strip_prefix("0::") {
            out.push(("/sys/fs/cgroup", p, "memory.max"));
        } else if let Some((ctrl, p)) = l.split_once(':').and_then(|(_, r)| r.split_once(':'))
            && ctrl.split(',').any(|c| c == "memory")
        {
            out.push(("/sys/fs/cgroup/memory", p, "memory.limit_in_bytes"));
        }
    }
    out
}

/// A cgroup limit [bytes]; None for `max` (v2's no limit) or anything unreadable (v1's "no
/// limit" is a huge number, which memory and swap undercut).
fn cgroup_max(text: &str) -> Option<f64> {
    text.trim().parse::<u64>().ok().map(|b| b as f64)
}

/// Why `silo run` refuses (CPU backend): the largest point to run needs more memory than this
/// process may use (`silo_plan::RESIDENT_BYTES_PER_GRAIN`, the estimate of the checker's W0305).
pub(crate) fn memory_refusal(
    experiments: &[silo_lang::Lowered],
    only: Option<&str>,
    spec: Option<&str>,
) -> Option<String> {
    let (limit, source) = memory_limit()?;
    let mut worst: Option<(f64, String)> = None;
    for e in experiments {
        if only.is_some_and(|x| x != e.name) {
            continue;
        }
        let points: Vec<usize> = match spec {
            None => (0..e.plans.len()).collect(),
            // A bad list is reported by the run itself.
            Some(s) => parse_points(s, e.plans.len()).unwrap_or_default(),
        };
        for k in points {
            let n = e.plans[k].grains.count;
            let need = n as f64 * silo_plan::RESIDENT_BYTES_PER_GRAIN;
            if need > limit && worst.as_ref().is_none_or(|(w, _)| need > *w) {
                let which = if e.plans.len() == 1 {
                    format!("experiment `{}`", e.name)
                } else {
                    format!(
                        "point {k} of `{}` ({})",
                        e.name,
                        crate::describe(&e.plans[k])
                    )
                };
                worst = Some((need, format!("{which} has {n} grains")));
            }
        }
    }
    let (need, which) = worst?;
    let gib = |b: f64| b / (1u64 << 30) as f64;
    Some(format!(
        "{which}: about {:.1} GiB of memory on the CPU ({:.0} B a grain), more than the {:.1} GiB \
         this process may use ({source}); nothing was run: run fewer grains, on a machine with \
         more memory, or with --backend cuda on a GPU that holds them",
        gib(need),
        silo_plan::RESIDENT_BYTES_PER_GRAIN,
        gib(limit)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn memory_limit_reads_meminfo_and_cgroups() {
        let meminfo =
            "MemTotal:       24576000 kB\nMemFree:         1000 kB\nSwapTotal:       1024 kB\n";
        assert_eq!(
            meminfo_bytes(meminfo),
            Some((24_576_000.0 + 1024.0) * 1024.0)
        );
        assert_eq!(
            meminfo_bytes("MemTotal: 10 kB\n"),
            Some(10240.0),
            "no swap line: none"
        );
        assert_eq!(meminfo_bytes("SwapTotal: 10 kB\n"), None);
        assert_eq!(
            cgroup_memory_files("12:cpu:/x\n0::/slurm/job_7\n"),
            vec![("/sys/fs/cgroup", "/slurm/job_7", "memory.max")]
        );
        assert_eq!(
            cgroup_memory_files("4:memory:/slurm/uid_0/job_7\n3:cpu,cpuacct:/\n0::/\n"),
            vec![
                (
                    "/sys/fs/cgroup/memory",
                    "/slurm/uid_0/job_7",
                    "memory.limit_in_bytes"
                ),
                ("/sys/fs/cgroup", "/", "memory.max")
            ]
        );
        assert!(cgroup_memory_files("3:cpu,cpuacct:/\n").is_empty());
        assert_eq!(cgroup_max("max\n"), None, "no limit");
        assert_eq!(cgroup_max("8589934592\n"), Some(8589934592.0));
        // This machine: some figure, positive, when Linux answers.
        if std::path::Path::new("/proc/meminfo").exists() {
            let (b, from) = memory_limit().expect("a limit from /proc/meminfo");
            assert!(b > 0.0, "{b} from {from}");
        }
    }
}
