#!/usr/bin/env python3
"""Summarises `gpu-bench --ab` JSON lines (scripts/gpu-run.sh bench-coop / bench-bin).

Usage: scripts/ab-table.py FILE.json [...]

For each system (grains) and setting (VAR=value): the best of the rounds (fewest µs/step),
the spread over the rounds (slowest / fastest), the stepping path, and whether the end kinetic
energies of every run of that system are equal (the same trajectory on each path). Then the
ratio of each value to the first value of its variable. Prints a Markdown table.
"""
import json
import sys
from collections import defaultdict


def main(paths):
    runs = []
    for p in paths:
        with open(p) as f:
            for line in f:
                line = line.strip()
                if line.startswith("{") and '"ab"' in line:
                    runs.append(json.loads(line))
    if not runs:
        sys.exit("ab-table: no --ab lines in " + " ".join(paths))
    by = defaultdict(list)
    order = []
    for r in runs:
        key = (r["grains"], r["ab"], r["value"])
        if key not in by:
            order.append(key)
        by[key].append(r)
    ke = defaultdict(set)
    for r in runs:
        ke[(r["grains"], r["ab"])].add(r["kinetic_energy_erg"])
    device = runs[0].get("device", "?")
    print(f"card: {device}\n")
    print("| grains | setting | stepping | best µs/step | particle-steps/s | spread | vs first | same trajectory |")
    print("|---:|---|---|---:|---:|---:|---:|---|")
    first = {}
    for key in order:
        g, var, val = key
        rs = by[key]
        best = min(r["us_per_step"] for r in rs)
        worst = max(r["us_per_step"] for r in rs)
        rate = max(r["particle_steps_per_second"] for r in rs)
        first.setdefault((g, var), best)
        ratio = first[(g, var)] / best
        same = "yes" if len(ke[(g, var)]) == 1 else f"NO ({len(ke[(g, var)])} energies)"
        step = rs[0].get("stepping", "?")
        print(
            f"| {g} | {var}={val} | {step} | {best:.2f} | {rate:.3e} | {worst / best:.3f} | {ratio:.2f}× | {same} |"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
