#!/usr/bin/env bash
# One device lease, two purposes, within the device tool's 600 s per command: first the next
# reproduction slice (docs/reproduction.md, "Next on the GPU"), then the GPU tests with the
# time left. Usage: scripts/gpu-slice.sh SLICE [SECONDS_FOR_SLICE=330]
#   SLICE: mu06_seeds | mu015_seeds | mu04_seeds | width40 | width40_4n | width40_3n | radius025 | fixed_wl | fixed_wl_wide | fixed_wl_6080 | fixed_wl_6080_2s | cap_clamp
#          | width60_sS | radius0167_sS (one seed S of the 36 000-grain rows, 15e6 steps)
#          | width80_sSa | width80_sSb (seed S of the 64 000-grain L = 80 cm row, 18e6 steps: part a
#            N = 8 000, 16 000, 64 000, part b N = 32 000, 48 000; ≈ 1.5e12 particle-steps each)
#          | radius0125_sSa | radius0125_sSb (seed S of the R_ave = 0.125 cm row at L = 20 cm, the same
#            grain counts and steps as width80_sS*: the R = 0.5 cm series' mass per height × 16)
#          | tests-only
#   (width40_4n / _3n: four / three grain counts instead of five, ≈ 70 % / 33 % of width40's cost;
#    fixed_wl_wide: fig. 6 at L = 50 … 80 cm, fixed_wl_6080 the three widths the CPU has not run;
#    fixed_wl_6080_2s: those with the CPU rows' 2 s lowering, mergeable with cpu_fixed_wl.parquet)
set -uo pipefail
slice=$1 secs=${2:-330}
long=(--set force_every=1000 --set field_every=200000
      --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s' --set 'stage.lower.duration=5.3 s')
# The L = 40 cm and R_ave series run 12e6 steps in the paper (L = 20 cm: 9e6): with the settle
# ending near 1 s, that is about 7 s of lowering (protocol C's 5.3 s is the L = 20 cm count).
long12=("${long[@]:0:6}" --set 'stage.lower.duration=7 s')
# The L = 60 cm and R_ave = 0.167 cm rows run 15e6 steps (10 s of model time at dt = 6.667e-7 s):
# the settle ends near 1 s, so 9 s of lowering.
long15=("${long[@]:0:6}" --set 'stage.lower.duration=9 s')
# The L = 80 cm and R_ave = 0.125 cm rows run 18e6 steps (12 s): the settle ends near 1 s, so 11 s
# of lowering.
long18=("${long[@]:0:6}" --set 'stage.lower.duration=11 s')
# Five heights: the R = 0.5 cm series' N = 500 … 4 000 at L = 20 cm times (0.5/0.167)² ≈ 9 for the
# same mass at R_ave = 0.167 cm, and at L = 60 cm the same counts (z/L ≈ 1.2 … 9.8).
n36=(--set 'grains.count=[4500, 9000, 18000, 27000, 36000]')
# 64 000-grain rows: the same z/L ≈ 1.2 … 9.8 at L = 80 cm is N = 8 000 … 64 000 (× 16); one seed's
# five heights are ≈ 3e12 particle-steps, more than one 10-minute command, so two parts a seed,
# balanced (88 000 and 80 000 grains in the ensemble).
n64a=(--set 'grains.count=[8000, 16000, 64000]')
n64b=(--set 'grains.count=[32000, 48000]')
ns=(--set 'grains.count=[500,1000,2000,3000,4000]')
# The protocol-C μ/ΔR slices leave the per-contact wall forces and the stress field behind (size);
# the width and R_ave rows keep them: the wall-friction mobilisation (wall_forces.parquet) and
# figs. 8 and 12 (stress_field.parquet, wall_profile.parquet) are read from them.
export EXCLUDE="wall_forces.parquet stress_field.parquet"
case $slice in width40*|radius025|width60_s*|radius0167_s*|width80_s*|radius0125_s*) export EXCLUDE="" ;; esac
if [ -n "${TESTS_FIRST:-}" ]; then
  timeout 240 bash scripts/gpu-run.sh tests 2>&1 | tail -25
  secs=$(( ${TOTAL:-570} - SECONDS - 40 ))
  if [ "$secs" -lt 250 ]; then echo "gpu-slice: no time left for $slice ($secs s)"; exit 0; fi
fi
case $slice in
  mu06_seeds)  bash scripts/campaign.sh "$slice" "$secs" examples/paper/mu.silo --set 'grains.friction=[0.6]' "${ns[@]}" --set seed=4..=12 "${long[@]}" ;;
  mu015_seeds) bash scripts/campaign.sh "$slice" "$secs" examples/paper/mu.silo --set 'grains.friction=[0.15]' "${ns[@]}" --set seed=4..=12 "${long[@]}" ;;
  mu04_seeds)  bash scripts/campaign.sh "$slice" "$secs" examples/paper/mu.silo --set 'grains.friction=[0.4]' "${ns[@]}" --set seed=4..=12 "${long[@]}" ;;
  width40)     bash scripts/campaign.sh "$slice" "$secs" examples/paper/width40.silo --set 'grains.count=[1600,4000,8000,12000,16000]' --set seed=1..=3 "${long12[@]}" ;;
  width40_3n)  bash scripts/campaign.sh width40 "$secs" examples/paper/width40.silo --set 'grains.count=[1600,4000,8000]' --set seed=1..=3 "${long12[@]}" ;;
  width40_4n)  bash scripts/campaign.sh width40 "$secs" examples/paper/width40.silo --set 'grains.count=[1600,4000,8000,16000]' --set seed=1..=3 "${long12[@]}" ;;
  radius025)   bash scripts/campaign.sh "$slice" "$secs" examples/paper/radius025.silo --set 'grains.count=[2000,4000,8000,12000,16000]' --set seed=1..=3 "${long12[@]}" ;;
  width60_s*)  bash scripts/campaign.sh "$slice" "$secs" examples/paper/width60.silo "${n36[@]}" --set "seed=[${slice#width60_s}]" "${long15[@]}" ;;
  radius0167_s*) bash scripts/campaign.sh "$slice" "$secs" examples/paper/radius0167.silo "${n36[@]}" --set "seed=[${slice#radius0167_s}]" "${long15[@]}" ;;
  width80_s*[ab]|radius0125_s*[ab])
               row=${slice%_s*} part=${slice: -1} seed=${slice##*_s}; seed=${seed%?}
               if [ "$part" = a ]; then counts=("${n64a[@]}"); else counts=("${n64b[@]}"); fi
               bash scripts/campaign.sh "$slice" "$secs" "examples/paper/$row.silo" "${counts[@]}" --set "seed=[$seed]" "${long18[@]}" ;;
  fixed_wl)    bash scripts/campaign.sh "$slice" "$secs" examples/paper/fixed_wl.silo --set seed=1..=3 --set force_every=1000 \
                 --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s' --set 'stage.lower.duration=5.3 s' ;;
  fixed_wl_wide) bash scripts/campaign.sh "$slice" "$secs" examples/paper/fixed_wl.silo --set 'silo.width=[50 cm, 60 cm, 70 cm, 80 cm]' \
                 --set seed=1..=3 --set force_every=1000 \
                 --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s' --set 'stage.lower.duration=5.3 s' ;;
  fixed_wl_6080) bash scripts/campaign.sh "$slice" "$secs" examples/paper/fixed_wl.silo --set 'silo.width=[60 cm, 70 cm, 80 cm]' \
                 --set seed=1..=3 --set force_every=1000 \
                 --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s' --set 'stage.lower.duration=5.3 s' ;;
  fixed_wl_6080_2s) bash scripts/campaign.sh "$slice" "$secs" examples/paper/fixed_wl.silo --set 'silo.width=[60 cm, 70 cm, 80 cm]' \
                 --set seed=1..=3 --set force_every=1000 \
                 --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s' --set 'stage.lower.duration=2 s' ;;
  cap_clamp)   bash scripts/campaign.sh "$slice" "$secs" examples/paper/mu.silo --set contact.cap=clamp --set 'grains.friction=[0.15,0.4,0.6]' "${ns[@]}" --set seed=1..=3 "${long[@]}" ;;
  tests-only)  ;;
  *) echo "unknown slice $slice"; exit 2 ;;
esac
[ -n "${DRY:-}" ] && exit 0  # DRY=1: the price only (printed by campaign.sh)
left=$((${TOTAL:-570} - SECONDS))
if [ -n "${TESTS_FIRST:-}" ]; then
  :
elif [ "$left" -gt 90 ]; then
  timeout "$left" bash scripts/gpu-run.sh tests 2>&1 | tail -25
else
  echo "gpu-slice: no time left for the tests ($left s)"
fi
