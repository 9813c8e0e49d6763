#!/usr/bin/env bash
# One slice of the reproduction campaign, on the GPU machine (binaries staged in .gpu/ by
# ../shared/tools/stage-gpu; no Rust there). Usage:
#   scripts/campaign.sh NAME SECONDS FILE [silo run options, e.g. --set ...]
# (DRY=1: print `silo plan`'s price of that run and stop; runs here, without a GPU.)
# Runs `silo run FILE` on CUDA into runs/NAME, stopped with SIGINT (silo's clean stop: the batch
# finishes, every table and the manifest are written, status `interrupted`, resumable) after
# SECONDS, then packs what the analysis needs — summaries, manifests, tables; no checkpoints,
# no snapshots, nor the tables named in $EXCLUDE (space-separated file names) — into
# $OUT/NAME.part.aa, .ab, … (15 MB pieces: the device tool returns files of at most 16 MiB;
# `cat NAME.part.* | tar xz` joins them), and the log with the card's name into $OUT/NAME.log.
set -uo pipefail
name=$1 secs=$2 file=$3; shift 3
if [ -n "${DRY:-}" ]; then  # DRY=1: print the price (silo plan) of what would run, run nothing
  bin=./.gpu/silo; [ -x "$bin" ] || bin=./target/release/silo
  echo "$name ($secs s): $("$bin" plan "$file" "$@" 2>&1 >/dev/null | head -1)"; exit 0
fi
out=${OUT:-gpu-out}; mkdir -p "$out" runs
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader > "$out/$name.card"
export SILO_REQUIRE_CUDA=1 CI=1
SECONDS=0
{ cat "$out/$name.card"; timeout -s INT -k 30 "$secs" ./.gpu/silo run "$file" --backend cuda --progress never --out "runs/$name" ${RESUME:+--resume} "$@"; } > "$out/$name.log" 2>&1
rc=$?
rm -f "$out/$name.card"
echo "rc=$rc wall_s=$SECONDS" | tee -a "$out/$name.log"
grep -E "ensemble|sweep summary|error" "$out/$name.log" | head -20
tail -3 "$out/$name.log"
# A slice that was cut (rc ≠ 0: SIGINT at SECONDS, a failure) keeps its checkpoints (≈ 1 KB a grain)
# so that it can go on on a later machine: unpack it into runs/, carry it with
# .gpu and run the same command with RESUME=1 (silo run --resume; docs/reproduction.md).
ex=(--exclude snapshots --exclude '*.tmp*')
[ "$rc" = 0 ] && ex+=(--exclude checkpoint.json)
for f in ${EXCLUDE:-}; do ex+=(--exclude "$f"); done
tar czf - -C runs "${ex[@]}" "$name" | split -b 15000000 - "$out/$name.part."
ls -la "$out"
