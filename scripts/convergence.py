#!/usr/bin/env python3
"""Convergence study of the reduced protocol (docs/reproduction.md), from the results of
examples/paper/convergence.silo: σ_zz at the base, averaged over the second half of a lowering
window of length T, for T = 0.25 … 3 s (read from forces.parquet by truncation), per settle
criterion and grain count, mean ± standard error over seeds. Usage:
    python3 scripts/convergence.py RESULTS/convergence
"""
import glob, json, sys
import numpy as np
import pyarrow.parquet as pq

WINDOWS = [0.25, 0.5, 1.0, 1.5, 2.0, 3.0]
rows = []
for m in sorted(glob.glob(sys.argv[1] + "/point_*/manifest.json")):
    j = json.load(open(m))
    pt = dict(j["plan"]["point"])
    width = j["plan"]["silo"]["width"]
    t = pq.read_table(m.replace("manifest.json", "forces.parquet")).to_pydict()
    tm, bn, st = np.array(t["time"]), np.array(t["base_normal"]), np.array(t["stage"])
    sel = st == "lower"
    tm, bn = tm[sel], bn[sel] / width
    t0 = tm[0]
    sig = {T: bn[(tm - t0 >= T / 2) & (tm - t0 <= T)].mean() for T in WINDOWS}
    rows.append((pt["ke_stop"], int(pt["grains.count"]), t0, sig))
print("| settle: KE below | N | settle ended at t [s] | " + " | ".join(f"σ_zz, T = {T} s" for T in WINDOWS) + " |")
print("|---|---|---|" + "---|" * len(WINDOWS))
for ke in sorted({r[0] for r in rows}, reverse=True):
    for n in sorted({r[1] for r in rows}):
        sub = [r for r in rows if r[0] == ke and r[1] == n]
        ts = np.array([r[2] for r in sub])
        cells = []
        for T in WINDOWS:
            v = np.array([r[3][T] for r in sub])
            cells.append(f"{v.mean():.4g} ± {v.std(ddof=1) / np.sqrt(len(v)):.2g}")
        print(f"| {ke:g} erg | {n} | {ts.mean():.2f} ({ts.min():.2f}–{ts.max():.2f}) | " + " | ".join(cells) + " |")
