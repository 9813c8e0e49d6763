#!/usr/bin/env python3
"""σ_zz at the base under each Coulomb-cap rule (contact.cap; docs/model.md), per grain count:
mean ± standard error over seeds, the ratio to the hydrostatic weight ρ_b g H, ρ_b, and each
rule's difference from `stop` in units of the combined standard error.
Usage: python3 scripts/cap-compare.py RULE=SUMMARY.parquet [RULE=SUMMARY.parquet …]
(the first is the reference). Prints a Markdown table. Needs pyarrow."""
import math
import sys

import pyarrow.parquet as pq


def stats(xs):
    n = len(xs)
    m = sum(xs) / n
    se = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1) / n) if n > 1 else float("nan")
    return m, se


def main(args):
    rules = [a.split("=", 1) for a in args]
    rows = {}
    for rule, path in rules:
        t = pq.read_table(path).to_pylist()
        for r in t:
            rows.setdefault((rule, r["grains"]), []).append(r)
    ref = rules[0][0]
    print("| rule | N | seeds | H [cm] | σ_zz [dyn/cm] | σ_zz / ρ_b g H | ρ_b [g/cm²] | vs " + ref + " |")
    print("|---|---|---|---|---|---|---|---|")
    for rule, _ in rules:
        for n in sorted({k[1] for k in rows if k[0] == rule}):
            rs = rows[(rule, n)]
            s, se = stats([r["base_stress"] for r in rs])
            h, _ = stats([r["column_height"] for r in rs])
            q, qe = stats([r["base_stress"] / (r["bulk_density"] * r["gravity"] * r["column_height"]) for r in rs])
            rho, rhoe = stats([r["bulk_density"] for r in rs])
            vs = ""
            if rule != ref and (ref, n) in rows:
                s0, se0 = stats([r["base_stress"] for r in rows[(ref, n)]])
                d = s - s0
                vs = f"{100 * d / s0:+.1f} % ({d / math.hypot(se, se0):+.1f}σ)"
            print(f"| {rule} | {n} | {len(rs)} | {h:.2f} | {s:.4g} ± {se:.2g} | {q:.3f} ± {qe:.3f} | {rho:.3f} ± {rhoe:.3f} | {vs} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
