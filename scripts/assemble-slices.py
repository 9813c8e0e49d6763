#!/usr/bin/env python3
"""Joins the result folders of one experiment run in several slices (e.g. one seed per device
call) into one results folder, as if it had run as one sweep, for `silo fit`, `silo plot` and
scripts/windows.py:

    python3 scripts/assemble-slices.py OUT SLICE/EXPERIMENT [SLICE2/EXPERIMENT …]
        [--keep TABLE …] [--field-of-tallest K]

The points are renumbered point_0000, point_0001, … in the order of their sweep coordinates
(every axis but the seed first, then the seed: the order `silo run` gives a sweep whose seed axis
is the last), and the folder's summary.parquet is the slices' summaries joined (a point present
twice is an error). Without --keep every file of a point is copied; with --keep only the tables
named (manifest.json and summary.parquet always), plus stress_field.parquet of the K tallest
points (the most grains) when --field-of-tallest K is given. Needs pyarrow."""
import argparse
import glob
import json
import os
import shutil
import sys

import pyarrow as pa
import pyarrow.parquet as pq


def points(folder):
    for m in sorted(glob.glob(os.path.join(folder, "point_*/manifest.json"))):
        plan = json.load(open(m))["plan"]
        coords = [(k, v) for k, v in plan["point"] if k != "seed"]
        yield (tuple(v for _, v in coords), plan["seed"]), os.path.dirname(m), plan["grains"]["count"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("slices", nargs="+")
    ap.add_argument("--keep", nargs="*", default=None)
    ap.add_argument("--field-of-tallest", type=int, default=0)
    a = ap.parse_args()
    if os.path.exists(a.out):
        sys.exit(f"{a.out} exists: assemble into a new folder")
    found = [p for s in a.slices for p in points(s)]
    keys = [k for k, _, _ in found]
    if len(set(keys)) != len(keys):
        sys.exit(f"a point appears twice: {next(k for k in keys if keys.count(k) > 1)}")
    found.sort(key=lambda p: p[0])
    # The K tallest points: the largest grain counts, all their seeds, K points in all.
    by_count = sorted(found, key=lambda p: (-p[2], p[0]))
    tallest = {d for _, d, _ in by_count[: a.field_of_tallest]}
    os.makedirs(a.out)
    for i, (_, src, _) in enumerate(found):
        dst = os.path.join(a.out, f"point_{i:04}")
        os.makedirs(dst)
        for f in sorted(os.listdir(src)):
            keep = (
                a.keep is None
                or f in ("manifest.json", "summary.parquet")
                or f in a.keep
                or (f == "stress_field.parquet" and src in tallest)
            )
            if keep and os.path.isfile(os.path.join(src, f)):
                shutil.copy2(os.path.join(src, f), os.path.join(dst, f))
    tables = [pq.read_table(os.path.join(s, "summary.parquet")) for s in a.slices]
    first = tables[0]
    joined = pa.concat_tables([first] + [t.select(first.schema.names).cast(first.schema) for t in tables[1:]])

    def row_key(point):
        coords = json.loads(point)
        return (tuple(v for k, v in coords if k != "seed"), next(v for k, v in coords if k == "seed"))

    order = sorted(range(joined.num_rows), key=lambda i: row_key(joined.column("point")[i].as_py()))
    joined = joined.take(pa.array(order))
    pq.write_table(joined, os.path.join(a.out, "summary.parquet"))
    print(f"{a.out}: {len(found)} points from {len(a.slices)} slices")


if __name__ == "__main__":
    main()
