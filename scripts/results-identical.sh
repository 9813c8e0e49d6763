#!/usr/bin/env bash
# Shows that two builds of `silo` write the same results: every example of examples/ (and
# examples/paper/), shrunk to its first point of 200 grains and 0.05 s of lowering, run on the
# CPU by both, and every file of the two results folders compared byte for byte — Parquet tables, snapshots,
# checkpoints, summaries — except what records the invocation itself: run.log, and in
# manifest.json the wall-clock fields (times, rate, source/out paths).
#
#   scripts/results-identical.sh OLD_SILO NEW_SILO [EXAMPLE.silo ...]
#
# Exit 0 when every pair is identical; otherwise the differing files are named.
set -euo pipefail
old=$(realpath "$1"); new=$(realpath "$2"); shift 2
cd "$(dirname "$0")/.."
examples=("$@")
[ ${#examples[@]} -gt 0 ] || examples=(examples/*.silo examples/paper/*.silo)
work=$(mktemp -d); trap 'rm -rf "$work"' EXIT
strip='del(.start_unix_s, .end_unix_s, .wall_time_s, .particle_steps_per_second, .source, .out, .device)'
status=0
for ex in "${examples[@]}"; do
  name=$(basename "$ex" .silo)
  for which in old new; do
    bin=$old; [ $which = new ] && bin=$new
    "$bin" run "$ex" --backend cpu --threads 1 --progress never --points 0 \
      --set grains.count=200 --set stage.lower.duration=0.05s --out "$work/$which/$name" >"$work/$which-$name.out" 2>&1 \
      || { echo "$ex: the $which build failed:"; tail -5 "$work/$which-$name.out"; status=1; continue 2; }
  done
  diffs=0
  while IFS= read -r f; do
    rel=${f#"$work/old/$name/"}
    case "$rel" in */run.log|run.log|*/.silo-lock|.silo-lock) continue ;; esac
    g="$work/new/$name/$rel"
    if [ ! -e "$g" ]; then echo "$ex: $rel only in the old results"; diffs=1; continue; fi
    case "$rel" in
      *manifest.json)
        cmp -s <(jq -S "$strip" "$f") <(jq -S "$strip" "$g") || { echo "$ex: $rel differs"; diffs=1; } ;;
      *)
        cmp -s "$f" "$g" || { echo "$ex: $rel differs"; diffs=1; } ;;
    esac
  done < <(find "$work/old/$name" -type f | sort)
  n_old=$(find "$work/old/$name" -type f ! -name run.log ! -name .silo-lock | wc -l)
  n_new=$(find "$work/new/$name" -type f ! -name run.log ! -name .silo-lock | wc -l)
  [ "$n_old" = "$n_new" ] || { echo "$ex: $n_old files before, $n_new after"; diffs=1; }
  if [ $diffs = 0 ]; then echo "$ex: identical ($n_old files)"; else status=1; fi
done
exit $status
