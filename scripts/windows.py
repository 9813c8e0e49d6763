#!/usr/bin/env python3
"""Janssen fits vs the lowering window (docs/reproduction.md): from one run with a long
lowering stage, writes one summary table per window T in which each point's σ_zz is the mean of
F_base/L over the second half of the first T seconds of lowering (the summary's rule, applied to
a truncated window; read from forces.parquet), so that `silo fit OUTDIR/T=…parquet` fits each
window as if the lowering had lasted T. A point whose run was stopped (status `interrupted`, e.g.
a GPU slice cut at its time bound) counts as completed in every window its lowering samples
cover, and keeps its status in the longer ones. Usage:
    python3 scripts/windows.py RESULTS/EXPERIMENT OUTDIR T1 [T2 …]     (T in seconds)
Needs pyarrow and numpy.
"""
import glob, json, os, sys
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

src, outdir, windows = sys.argv[1], sys.argv[2], [float(t) for t in sys.argv[3:]]
summary = pq.read_table(os.path.join(src, "summary.parquet"))
cols = summary.to_pydict()

def key(friction, grains, seed, dr, width):
    return (round(friction, 9), int(grains), int(seed), round(dr, 9), round(width, 9))

sig = {}  # key -> {T: (mean, sem, n)}
for m in sorted(glob.glob(os.path.join(src, "point_*/manifest.json"))):
    j = json.load(open(m))
    p = j["plan"]
    k = key(p["grains"]["friction"], p["grains"]["count"], p["seed"],
            p["grains"]["radius_half_width"], p["silo"]["width"])
    t = pq.read_table(m.replace("manifest.json", "forces.parquet"), columns=["time", "stage", "base_normal"]).to_pydict()
    tm, st, bn = np.array(t["time"]), np.array(t["stage"]), np.array(t["base_normal"])
    sel = st == "lower"
    tm, s = tm[sel], bn[sel] / p["silo"]["width"]
    t0 = tm[0] if len(tm) else 0.0
    covered = (tm[-1] - t0) if len(tm) else 0.0
    sig[k] = {}
    for T in windows:
        w = s[(tm - t0 >= T / 2) & (tm - t0 <= T)]
        sig[k][T] = (w.mean(), w.std(ddof=1) / np.sqrt(len(w)), len(w)) if len(w) > 1 else (np.nan, np.nan, 0)
        sig[k][T] += (covered >= T - 2e-3,)  # samples every 1 000 steps: within 0.7 ms of T

os.makedirs(outdir, exist_ok=True)
keys = [key(f, g, s, d, w) for f, g, s, d, w in zip(cols["friction"], cols["grains"], cols["seed"],
                                                    cols["radius_half_width"], cols["width"])]
missing = [k for k in keys if k not in sig]
if missing:
    sys.exit(f"{len(missing)} summary rows have no point folder, e.g. {missing[0]}")
for T in windows:
    out = dict(cols)
    out["base_stress"] = [sig[k][T][0] for k in keys]
    out["base_stress_stderr"] = [sig[k][T][1] for k in keys]
    out["base_stress_samples"] = [sig[k][T][2] for k in keys]
    out["status"] = ["completed" if sig[k][T][3] else st for k, st in zip(keys, cols["status"])]
    table = pa.Table.from_pydict(out, schema=summary.schema)
    path = os.path.join(outdir, f"T={T:g}s.parquet")
    pq.write_table(table, path)
    print(path, table.num_rows, "rows")
