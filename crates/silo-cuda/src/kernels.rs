//! The kernel source and its NVRTC compilation (cached per process).

pub use crate::abi::{Gather, Variant};
use cudarc::nvrtc::{CompileOptions, Ptx, compile_ptx_with_opts};
use std::sync::Mutex;

/// The CUDA C source of every kernel, embedded in the binary: the step (`dem.cu`) and the
/// measurements (`measure.cu`), compiled as one module with the per-function parity kernel
/// (`parity.cu`, [`crate::parity`]).
pub const KERNEL_SOURCE: &str = concat!(
    include_str!("kernels/dem.cu"),
    "\n",
    include_str!("kernels/measure.cu"),
    "\n",
    include_str!("kernels/parity.cu")
);

/// Whether libnvrtc can be loaded here (never panics).
pub fn nvrtc_available() -> bool {
    // SAFETY: only probes whether the NVRTC library can be loaded.
    unsafe { cudarc::nvrtc::sys::is_culib_present() }
}

static CACHE: Mutex<Vec<((String, Variant), String)>> = Mutex::new(Vec::new());

/// Compiles [`KERNEL_SOURCE`] to PTX for `arch` (e.g. "compute_90"), with the options the
/// backend uses (the default [`Variant`]: no register cap, scalar gathers), and caches the
/// result per architecture. Errors carry NVRTC's log.
pub fn compile_ptx(arch: &str) -> Result<String, String> {
    compile_ptx_with(arch, Variant::default())
}

/// [`compile_ptx`] for one variant of the step kernels (SILO_CUDA_MAXREG, SILO_CUDA_GATHER),
/// cached per architecture and variant.
pub fn compile_ptx_with(arch: &str, variant: Variant) -> Result<String, String> {
    if !nvrtc_available() {
        return Err("libnvrtc is not available (install the CUDA toolkit or the nvidia-cuda-nvrtc wheel and put its lib folder on LD_LIBRARY_PATH)".into());
    }
    let mut cache = CACHE.lock().map_err(|_| "PTX cache poisoned".to_string())?;
    let key = (arch.to_string(), variant);
    if let Some((_, ptx)) = cache.iter().find(|(k, _)| *k == key) {
        return Ok(ptx.clone());
    }
    let opts = CompileOptions {
        options: nvrtc_options(arch, variant),
        name: Some("dem.cu".into()),
        ..Default::default()
    };
    let ptx: Ptx = compile_ptx_with_opts(KERNEL_SOURCE, opts)
        .map_err(|e| format!("NVRTC failed for {arch}: {e:?}"))?;
    let src = ptx.to_src();
    cache.push((key, src.clone()));
    Ok(src)
}

/// NVRTC's options for [`KERNEL_SOURCE`], PTX or CUBIN alike: IEEE square root and division, no
/// multiply–add contracted (the CPU's arithmetic, operation for operation), the target `arch`,
/// C++17, and the shared constants and `variant` as `-D` options.
fn nvrtc_options(arch: &str, variant: Variant) -> Vec<String> {
    [
        vec![
            "--prec-sqrt=true".to_string(),
            "--prec-div=true".into(),
            "--fmad=false".into(),
            format!("--gpu-architecture={arch}"),
            "--std=c++17".into(),
        ],
        crate::abi::nvrtc_defines(variant),
    ]
    .concat()
}

/// Compiles [`KERNEL_SOURCE`] for `variant` to machine code (a CUBIN) for the card `arch` (e.g.
/// "sm_90"), with the options of [`compile_ptx_with`] (`nvrtc_options`: the same arithmetic). A PTX module is compiled by the driver when it is
/// loaded, and the driver holds the context meanwhile (seconds for this source on a machine whose
/// compute cache is cold, every other call on the context waiting); a CUBIN loads at once. Not
/// cached. Errors carry NVRTC's log.
pub fn compile_cubin_with(arch: &str, variant: Variant) -> Result<Vec<u8>, String> {
    use cudarc::nvrtc::{result, sys};
    if !nvrtc_available() {
        return Err("libnvrtc is not available".into());
    }
    let options = nvrtc_options(arch, variant);
    let src = std::ffi::CString::new(KERNEL_SOURCE).map_err(|e| e.to_string())?;
    let prog = result::create_program(&src, Some(c"dem.cu")).map_err(|e| format!("{e:?}"))?;
    // SAFETY: `prog` was created just above and is destroyed once, at the end; the buffers
    // handed to NVRTC are as long as the sizes it reported.
    let out = unsafe {
        match result::compile_program(prog, &options) {
            Err(e) => {
                let log = result::get_program_log(prog)
                    .map(|l| {
                        std::ffi::CStr::from_ptr(l.as_ptr())
                            .to_string_lossy()
                            .into_owned()
                    })
                    .unwrap_or_default();
                Err(format!("NVRTC failed for {arch}: {e:?}: {log}"))
            }
            Ok(()) => {
                let mut size = 0usize;
                sys::nvrtcGetCUBINSize(prog, &mut size)
                    .result()
                    .and_then(|_| {
                        let mut bin = vec![0u8; size];
                        sys::nvrtcGetCUBIN(prog, bin.as_mut_ptr().cast())
                            .result()
                            .map(|_| bin)
                    })
                    .map_err(|e| format!("NVRTC gave no CUBIN for {arch}: {e:?}"))
            }
        }
    };
    // SAFETY: created above, not destroyed before.
    let _ = unsafe { result::destroy_program(prog) };
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The global loads of entry `e` (kernel `name`) whose address derives from its pointer
    /// parameters `params` (by index): registers loaded from those parameters, then every
    /// register an instruction computes from a tracked one, to a fixed point.
    fn loads_through(e: &str, name: &str, params: &[usize]) -> Vec<String> {
        let body = &e[e.find('{').expect("a body")..];
        let ins: Vec<&str> = body
            .lines()
            .map(|l| l.trim().trim_end_matches(';'))
            .filter(|l| !l.is_empty() && !l.starts_with("//"))
            .collect();
        let words = |l: &str| -> Vec<String> {
            l.replace(',', " ")
                .split_whitespace()
                .map(|w| w.trim_matches(|c| c == '[' || c == ']').to_string())
                .collect()
        };
        let mut tracked = std::collections::HashSet::new();
        for l in &ins {
            let w = words(l);
            if w.len() == 3 && w[0] == "ld.param.u64" {
                let p = w[2].strip_prefix(&format!("{name}_param_"));
                if p.and_then(|p| p.parse::<usize>().ok())
                    .is_some_and(|p| params.contains(&p))
                {
                    tracked.insert(w[1].clone());
                }
            }
        }
        loop {
            let before = tracked.len();
            for l in &ins {
                let w = words(l);
                if w.len() < 3 || w[0].starts_with("ld.") || w[0].starts_with("st.") {
                    continue;
                }
                if w[1].starts_with("%rd") && w[2..].iter().any(|s| tracked.contains(s)) {
                    tracked.insert(w[1].clone());
                }
            }
            if tracked.len() == before {
                break;
            }
        }
        ins.iter()
            .filter(|l| l.starts_with("ld.global"))
            .filter(|l| {
                let w = words(l);
                // the address is a load's last operand (after one register, or a {…} vector)
                w.len() >= 3
                    && w.last()
                        .is_some_and(|a| tracked.contains(a.split('+').next().unwrap_or("")))
            })
            .map(|l| l.to_string())
            .collect()
    }

    /// The PTX of one entry, from its name to the next entry.
    fn entry_of(ptx: &str, name: &str) -> String {
        ptx.split(".entry ")
            .find(|e| e.starts_with(&format!("{name}(")))
            .unwrap_or_else(|| panic!("no entry {name}"))
            .to_string()
    }

    /// Whether libnvrtc is here; where it is absent the test is skipped (with a line saying so),
    /// unless SILO_REQUIRE_NVRTC=1 (CI sets it, having installed the nvidia-cuda-nvrtc wheel),
    /// which fails it.
    fn nvrtc_here() -> bool {
        if nvrtc_available() {
            return true;
        }
        assert!(
            std::env::var("SILO_REQUIRE_NVRTC").as_deref() != Ok("1"),
            "SILO_REQUIRE_NVRTC=1 but libnvrtc is missing"
        );
        eprintln!("skipped: libnvrtc not available");
        false
    }

    /// The CUBIN a compacted ensemble's preloaded kernels come from: NVRTC makes machine code
    /// for sm_90 (an ELF image) for the small systems' variant, without a GPU.
    #[test]
    fn kernels_compile_to_a_cubin_for_sm90() {
        if !nvrtc_here() {
            return;
        }
        let v = Variant {
            pdl: true,
            hoist: true,
            ..Variant::default()
        };
        let bin = compile_cubin_with("sm_90", v).unwrap_or_else(|e| panic!("{e}"));
        assert!(
            bin.len() > 10_000 && bin.starts_with(b"\x7fELF"),
            "{} bytes",
            bin.len()
        );
        let e = compile_cubin_with("sm_1", v).unwrap_err();
        assert!(e.contains("sm_1"), "{e}");
    }

    /// Every kernel compiles to PTX for sm_90 through the backend's own code path.
    #[test]
    fn kernels_compile_for_sm90() {
        if !nvrtc_here() {
            return;
        }
        let ptx = compile_ptx("compute_90").unwrap_or_else(|e| panic!("{e}"));
        // SILO_PTX_OUT=FILE keeps the PTX, e.g. for `ptxas -arch=sm_90 -v FILE` (registers,
        // spills: docs/performance.md).
        if let Ok(path) = std::env::var("SILO_PTX_OUT") {
            std::fs::write(&path, &ptx).unwrap_or_else(|e| panic!("writing {path}: {e}"));
        }
        for k in [
            "dem_step",
            "dem_step_l2",
            "dem_step_l4",
            "dem_step_fused",
            "dem_step_fused_l2",
            "dem_step_fused_l4",
            "dem_step_l8",
            "dem_step_fused_l8",
            "dem_steps_persist_l8",
            "dem_steps_coop",
            "dem_bin",
            "dem_bin_due",
            "dem_build",
            "dem_counter",
            "dem_pack",
            "dem_record",
            "dem_reduce",
            "obs_stress",
            "obs_walls",
            "obs_profile",
            "obs_psi6_grain",
            "obs_psi6_sum",
            "parity_contact",
        ] {
            assert!(
                ptx.contains(&format!(".entry {k}")),
                "kernel {k} missing from the PTX"
            );
        }
        // The cooperative kernel reads what other blocks write in the same launch (predictor
        // rows, cell grids, flags) past L1 (ld.global.cg), which the per-step kernels, where a
        // kernel boundary orders everything, need not.
        let entry = |name: &str| entry_of(&ptx, name);
        let coop = entry("dem_steps_coop");
        assert!(
            coop.contains("ld.global.cg.f64"),
            "dem_steps_coop reads rows through L1"
        );
        assert!(
            coop.contains("ld.global.cg.s32") || coop.contains("ld.global.cg.u32"),
            "dem_steps_coop reads cells or flags through L1"
        );
        assert!(
            coop.contains("ld.acquire.gpu"),
            "the grid barrier's acquire load is missing"
        );
        for k in [
            "dem_step",
            "dem_step_l2",
            "dem_step_l4",
            "dem_step_fused",
            "dem_step_fused_l2",
            "dem_step_fused_l4",
            "dem_build",
        ] {
            assert!(!entry(k).contains(".cg."), "{k} bypasses L1 without need");
        }
        // The fused kernel is dem_build's and dem_step's device functions in one launch: the
        // same kinds of floating-point instruction as the two together.
        let (step_e, build_e, fused_e) = (
            entry("dem_step"),
            entry("dem_build"),
            entry("dem_step_fused"),
        );
        let mut both = flops(&step_e);
        both.extend(flops(&build_e));
        both.sort_unstable();
        both.dedup();
        assert_eq!(
            flops(&fused_e),
            both,
            "dem_step_fused's arithmetic is not dem_build's and dem_step's"
        );
        // The same for the lanes variants (dem_build's and dem_step_l2/_l4's together), whose
        // lanes read the list their first lane rebuilt in the same launch: never through the
        // read-only cache, in either gather variant (below, `loads_through`).
        for l in [2, 4] {
            let lanes_step = entry(&format!("dem_step_l{l}"));
            let mut both = flops(&lanes_step);
            both.extend(flops(&build_e));
            both.sort_unstable();
            both.dedup();
            let e = entry(&format!("dem_step_fused_l{l}"));
            assert_eq!(
                flops(&e),
                both,
                "dem_step_fused_l{l}'s arithmetic is not dem_build's and dem_step_l{l}'s"
            );
            assert!(
                e.contains("bar.warp.sync"),
                "dem_step_fused_l{l} lacks its warp barrier"
            );
        }
        // No multiply-add anywhere but in ψ6, whose atan2 and sincos come from CUDA's math
        // library (which uses fma by design; ψ6 is compared with a tolerance, not bitwise).
        for entry in ptx.split(".entry ").skip(1) {
            let name = entry.split('(').next().unwrap_or("");
            assert!(
                name == "obs_psi6_grain" || !entry.contains("fma.rn.f64"),
                "a multiply-add was contracted in {name}: CPU parity would break"
            );
        }
        // SILO_CUDA_MAXREG caps the step kernels' registers (PTX .maxnreg) and nothing else,
        // and leaves the arithmetic alone.
        assert!(
            !ptx.contains(".maxnreg"),
            "a register cap without SILO_CUDA_MAXREG"
        );
        // Programmatic dependent launch (SILO_CUDA_PDL): compiled in only when asked for; then
        // every per-step kernel waits for the previous kernel before its first memory access,
        // and its arithmetic is unchanged; no other kernel waits.
        assert!(
            !ptx.contains("griddepcontrol"),
            "griddepcontrol without SILO_CUDA_PDL"
        );
        let pdl = compile_ptx_with(
            "compute_90",
            Variant {
                pdl: true,
                ..Variant::default()
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        for k in [
            "dem_build",
            "dem_step",
            "dem_step_l2",
            "dem_step_l4",
            "dem_bin_due",
            "dem_step_fused",
            "dem_step_fused_l2",
            "dem_step_fused_l4",
        ] {
            let e = entry_of(&pdl, k);
            let wait = e
                .find("griddepcontrol.wait")
                .unwrap_or_else(|| panic!("{k}: no wait"));
            assert!(
                e.contains("griddepcontrol.launch_dependents"),
                "{k}: no trigger"
            );
            let first_access = ["ld.global", "st.global", "atom.global", "red.global"]
                .iter()
                .filter_map(|op| e.find(op))
                .min()
                .unwrap_or(usize::MAX);
            assert!(wait < first_access, "{k} touches memory before it waits");
            assert_eq!(flops(&e), flops(&entry(k)), "{k}'s arithmetic changed");
        }
        for k in [
            "dem_bin",
            "dem_counter",
            "dem_steps_coop",
            "dem_record",
            "dem_reduce",
            "obs_stress",
        ] {
            assert!(
                !entry_of(&pdl, k).contains("griddepcontrol"),
                "{k} waits without need"
            );
        }
        let capped = compile_ptx_with(
            "compute_90",
            Variant {
                maxreg: 80,
                gather: Gather::Scalar,
                ..Variant::default()
            },
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let capped_entry = |name: &str| entry_of(&capped, name);
        for k in ["dem_step", "dem_step_fused", "dem_build"] {
            assert!(capped_entry(k).contains(".maxnreg 80"), "{k} is not capped");
            let body = |e: &str| e[e.find('{').expect("a body")..].to_string();
            assert_eq!(
                body(&capped_entry(k)),
                body(&entry(k)),
                "{k}'s code changed with the cap"
            );
        }
        assert!(!capped_entry("dem_steps_coop").contains(".maxnreg"));
        // SILO_CUDA_GATHER=vector and =ahead change the order and width of dem_step's loads, not
        // its operations: the same kinds of floating-point instruction (their static counts
        // differ with the loop's shape), none contracted; that the results are the same bits is
        // the GPU tests' job (scripts/gpu-run.sh). Scalar (the default) has neither restricted
        // pointers (read-only-cache loads) nor 16-byte loads. SILO_PTX_AHEAD_OUT=FILE keeps the
        // ahead PTX.
        fn flops(e: &str) -> Vec<&str> {
            let mut ops: Vec<&str> = e
                .split_whitespace()
                .filter(|w| w.ends_with(".f64") && !w.starts_with("ld.") && !w.starts_with("st."))
                .filter(|w| {
                    !w.starts_with("mov.") && !w.starts_with("selp.") && !w.starts_with("setp.")
                })
                .collect();
            ops.sort_unstable();
            ops.dedup();
            ops
        }
        let scalar_step = entry("dem_step");
        assert!(
            !scalar_step.contains("ld.global.nc") && !scalar_step.contains(".v2.f64"),
            "the default gathers are not the scalar ones"
        );
        for (gather, path) in [
            (Gather::Vector, None),
            (Gather::Ahead, std::env::var("SILO_PTX_AHEAD_OUT").ok()),
        ] {
            let ptx = compile_ptx_with(
                "compute_90",
                Variant {
                    maxreg: 0,
                    gather,
                    ..Variant::default()
                },
            )
            .unwrap_or_else(|e| panic!("{e}"));
            if let Some(path) = path {
                std::fs::write(&path, &ptx).unwrap_or_else(|e| panic!("writing {path}: {e}"));
            }
            for k in ["dem_step_fused_l2", "dem_step_fused_l4"] {
                let e = entry_of(&ptx, k);
                assert!(!e.contains("fma.rn.f64"), "a multiply-add in {k}");
                // ref_pos, ids, len, zeta: parameters 13 to 16.
                let list = loads_through(&e, k, &[13, 14, 15, 16]);
                assert!(!list.is_empty(), "{k}: no load of its list found");
                assert!(
                    list.iter().all(|l| !l.contains(".nc")),
                    "{k} ({gather:?}) reads the list it rebuilt through the read-only cache: {list:?}"
                );
            }
            // The check can fail: dem_step_l2 reads its (read-only) list through that cache.
            let e = entry_of(&ptx, "dem_step_l2");
            assert!(
                loads_through(&e, "dem_step_l2", &[14, 15])
                    .iter()
                    .any(|l| l.contains(".nc")),
                "dem_step_l2 ({gather:?}) has no read-only-cache load of its list"
            );
            for k in ["dem_step", "dem_step_l2", "dem_step_l4", "dem_step_fused"] {
                let e = entry_of(&ptx, k);
                assert!(
                    !e.contains("fma.rn.f64"),
                    "a multiply-add in {k} ({gather:?})"
                );
                assert!(
                    e.contains("ld.global.nc.v2.f64"),
                    "{k} ({gather:?}) reads rows without 16-byte read-only loads"
                );
                assert_eq!(
                    flops(&e),
                    flops(&entry(k)),
                    "{gather:?} changed {k}'s arithmetic"
                );
            }
        }
        // SILO_CUDA_HOIST: the one-kernel-a-step kernels with several threads a grain issue the
        // grain's own row and every partner row of its lane's slots (loads through pred_in,
        // parameter 6) before the silo's parameters (through silos, parameter 1), where without
        // it the parameters come first; their arithmetic and every other kernel are unchanged,
        // and the list they rebuild is still never read through the read-only cache.
        let small = |hoist| {
            compile_ptx_with(
                "compute_90",
                Variant {
                    gather: Gather::Ahead,
                    hoist,
                    ..Variant::default()
                },
            )
            .unwrap_or_else(|e| panic!("{e}"))
        };
        let (plain, hoisted) = (small(false), small(true));
        let rows_before_params = |e: &str, k: &str| {
            let rows = loads_through(e, k, &[6]);
            let params = loads_through(e, k, &[1]);
            let lines = e.lines().map(|l| l.trim().trim_end_matches(';'));
            lines
                .take_while(|l| !params.iter().any(|p| p == l))
                .filter(|l| rows.iter().any(|r| r == l))
                .count()
        };
        for (k, lanes) in [
            ("dem_step_fused_l2", 2),
            ("dem_step_fused_l4", 4),
            ("dem_step_fused_l8", 8),
        ] {
            let (p, h) = (entry_of(&plain, k), entry_of(&hoisted, k));
            assert_eq!(rows_before_params(&p, k), 0, "{k} without SILO_CUDA_HOIST");
            let rows = 3 * (1 + silo_dem::neighbor::SLOTS / lanes);
            assert!(
                rows_before_params(&h, k) >= rows,
                "{k} hoisted: {} row loads before the silo's parameters, {rows} expected",
                rows_before_params(&h, k)
            );
            assert_eq!(
                flops(&h),
                flops(&p),
                "SILO_CUDA_HOIST changed {k}'s arithmetic"
            );
            assert!(!h.contains("fma.rn.f64"), "a multiply-add in {k} hoisted");
            let list = loads_through(&h, k, &[13, 14, 15, 16]);
            assert!(
                !list.is_empty() && list.iter().all(|l| !l.contains(".nc")),
                "{k} hoisted reads the list it rebuilt through the read-only cache: {list:?}"
            );
        }
        let body = |ptx: &str, k: &str| {
            let e = entry_of(ptx, k);
            e[e.find('{').expect("a body")..].to_string()
        };
        for k in [
            "dem_step",
            "dem_step_l4",
            "dem_step_fused",
            "dem_build",
            "dem_bin_due",
        ] {
            assert_eq!(
                body(&hoisted, k),
                body(&plain, k),
                "SILO_CUDA_HOIST changed {k}"
            );
        }
        // SILO_CUDA_PREFETCH: dem_step (on the large systems' path: vector gathers, 80 registers)
        // prefetches its first five list slots' ids and ζ into L1 and six lines of its own state
        // into L2, with the same arithmetic; no kernel prefetches without it, and no other
        // kernel changes.
        assert!(
            !ptx.contains("prefetch.global"),
            "a prefetch without SILO_CUDA_PREFETCH"
        );
        let large = |prefetch| {
            compile_ptx_with(
                "compute_90",
                Variant {
                    maxreg: 80,
                    gather: Gather::Vector,
                    prefetch,
                    ..Variant::default()
                },
            )
            .unwrap_or_else(|e| panic!("{e}"))
        };
        let (none, prefetched) = (large(false), large(true));
        let (p, i) = (
            entry_of(&prefetched, "dem_step"),
            entry_of(&none, "dem_step"),
        );
        assert!(
            !i.contains("prefetch.global"),
            "dem_step prefetches without it"
        );
        assert_eq!(
            (
                p.matches("prefetch.global.L1").count(),
                p.matches("prefetch.global.L2").count()
            ),
            (10, 6),
            "dem_step's prefetches"
        );
        assert_eq!(
            flops(&p),
            flops(&i),
            "SILO_CUDA_PREFETCH changed dem_step's arithmetic"
        );
        assert!(
            !p.contains("fma.rn.f64"),
            "a multiply-add in dem_step prefetching"
        );
        for k in ["dem_step_l4", "dem_step_fused", "dem_build", "dem_bin_due"] {
            assert_eq!(
                body(&prefetched, k),
                body(&none, k),
                "SILO_CUDA_PREFETCH changed {k}"
            );
        }
        // SILO_CUDA_PERSIST: dem_steps_persist_l2/_l4 step with the hoisted one-kernel-a-step
        // kernels' arithmetic (the same kinds of floating-point instruction, none contracted);
        // they read nothing through the read-only cache (every array but 1/m and 1/I is written
        // in the launch), every load of a predictor row (pred_a, pred_b: parameters 6 and 7) goes
        // through L2 only (rows other blocks wrote since the last barrier), and the barrier's
        // arrival is a release at GPU scope. The control: the one-kernel-a-step kernel, which
        // reads rows written by the previous launch, loads them through L1.
        // The kernels whose barrier carries the rebuild vote (SILO_CUDA_PERSIST_SYNC=vote)
        // reduce it over the block (__syncthreads_or) and arrive with one 64-bit add.
        for (k, fused) in [
            ("dem_steps_persist_l2", "dem_step_fused_l2"),
            ("dem_steps_persist_l4", "dem_step_fused_l4"),
            ("dem_steps_persist_l8", "dem_step_fused_l8"),
            ("dem_steps_persist_flag_l2", "dem_step_fused_l2"),
            ("dem_steps_persist_flag_l4", "dem_step_fused_l4"),
            ("dem_steps_persist_vote_l2", "dem_step_fused_l2"),
            ("dem_steps_persist_vote_l4", "dem_step_fused_l4"),
            ("dem_steps_persist_defer_l2", "dem_step_fused_l2"),
            ("dem_steps_persist_defer_l4", "dem_step_fused_l4"),
            ("dem_steps_persist_every_l2", "dem_step_fused_l2"),
            ("dem_steps_persist_every_l4", "dem_step_fused_l4"),
            ("dem_steps_reload_l2", "dem_step_fused_l2"),
            ("dem_steps_reload_l4", "dem_step_fused_l4"),
        ] {
            let (e, f) = (entry_of(&hoisted, k), entry_of(&hoisted, fused));
            assert_eq!(flops(&e), flops(&f), "{k}'s arithmetic is not {fused}'s");
            assert!(!e.contains("fma.rn.f64"), "a multiply-add in {k}");
            assert!(
                !e.contains("ld.global.nc"),
                "{k} reads through the read-only cache"
            );
            let rows = loads_through(&e, k, &[6, 7]);
            assert!(rows.len() >= 6, "{k}: {} row loads found", rows.len());
            assert!(
                rows.iter().all(|l| l.starts_with("ld.global.cg")),
                "{k} loads a predictor row through L1: {rows:?}"
            );
            let votes = k.contains("persist_l") || k.contains("persist_vote");
            let arrival = if votes {
                "red.release.gpu.global.add.u64"
            } else {
                "red.release.gpu.global.add.u32"
            };
            assert!(
                e.contains(arrival),
                "{k}'s barrier arrival is not a release ({arrival})"
            );
            assert_eq!(
                e.contains("bar.red.or.pred"),
                votes,
                "{k}: a block's vote (__syncthreads_or) where there should be none, or none where there should"
            );
            assert!(
                loads_through(&f, fused, &[6])
                    .iter()
                    .any(|l| !l.starts_with("ld.global.cg")),
                "{fused} (the control) loads its rows through L2 only"
            );
            assert_eq!(
                entry_of(&plain, k),
                entry_of(&hoisted, k),
                "SILO_CUDA_HOIST changed {k}"
            );
        }
    }
}
