#!/usr/bin/env python3
"""Summarises scripts/gpu-run.sh's old-against-new benchmark (issue27's ab27.json, bench-ab).

Usage: scripts/ab-bins.py FILE.json

Each line is {"bin": NAME, "round": R, "run": {gpu-bench's JSON line}}. For each system (grains)
and build: the best of the rounds (fewest µs/step), the spread over the rounds (slowest /
fastest), and whether every run of that system, by either build, ended with the same kinetic
energy (the same trajectory). Then each build's best against the first build's. A Markdown table.
"""
import json
import sys
from collections import defaultdict


def main(path):
    runs = []
    with open(path) as f:
        # gpu-run.sh writes the wrapper's opening, gpu-bench's JSON line, then the closing brace
        # on a line of its own: join them.
        text = f.read().replace("\n}", "}")
        for line in text.splitlines():
            line = line.strip()
            if not line.startswith("{"):
                continue
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a run cut short leaves an unfinished line
            if isinstance(r.get("run"), dict):
                runs.append(r)
    if not runs:
        sys.exit(f"ab-bins: no complete runs in {path}")
    bins = []
    by = defaultdict(list)
    ke = defaultdict(set)
    for r in runs:
        b, g = r["bin"], r["run"]["grains"]
        if b not in bins:
            bins.append(b)
        by[(g, b)].append(r["run"])
        ke[g].add(r["run"]["kinetic_energy_erg"])
    print(f"card: {runs[0]['run'].get('device', '?')}\n")
    print("| grains | build | path | best µs/step | particle-steps/s | spread | vs " + bins[0] + " | same trajectory |")
    print("|---:|---|---|---:|---:|---:|---:|---|")
    for g in sorted({g for g, _ in by}):
        base = None
        for b in bins:
            rs = by.get((g, b))
            if not rs:
                continue
            best = min(r["us_per_step"] for r in rs)
            worst = max(r["us_per_step"] for r in rs)
            rate = max(r["particle_steps_per_second"] for r in rs)
            base = base or best
            same = "yes" if len(ke[g]) == 1 else f"NO ({len(ke[g])} energies)"
            print(f"| {g} | {b} | {rs[0].get('stepping', '?')} | {best:.2f} | {rate:.3e} | "
                  f"{worst / best:.3f} ({len(rs)} runs) | {base / best:.3f}× | {same} |")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
