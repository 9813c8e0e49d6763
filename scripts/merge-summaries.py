#!/usr/bin/env python3
"""Merges summary tables of the same experiment run in several slices (e.g. more seeds later)
into one, for `silo fit`: python3 scripts/merge-summaries.py OUT.parquet IN.parquet IN2.parquet …

Rows are taken as they are (a point is named by its axis coordinates, so slices with different
seeds never clash); a point present twice is an error. Columns follow the first table; a later
table must have all of them (extra ones are dropped) and is cast to the first one's types.
Needs pyarrow."""
import sys

import pyarrow as pa
import pyarrow.parquet as pq


def main(out, inputs):
    tables = [pq.read_table(p) for p in inputs]
    first = tables[0]
    names = first.schema.names
    merged = [first]
    for path, t in zip(inputs[1:], tables[1:]):
        missing = [n for n in names if n not in t.schema.names]
        if missing:
            sys.exit(f"{path}: lacks the columns {missing} of {inputs[0]}")
        merged.append(t.select(names).cast(first.schema))
    table = pa.concat_tables(merged)
    keys = [(e, p) for e, p in zip(table.column("experiment").to_pylist(), table.column("point").to_pylist())]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        sys.exit(f"point {dup[1]} of experiment {dup[0]} appears twice")
    pq.write_table(table, out)
    print(f"{out}: {table.num_rows} rows from {len(inputs)} tables")


if __name__ == "__main__":
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2:])
