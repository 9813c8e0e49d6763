#!/usr/bin/env bash
# Runs on the GPU machine over binaries staged in .gpu/ (built here by scripts/stage-gpu.sh;
# the GPU machine has no Rust). Usage: scripts/gpu-run.sh [issue27] [issue27d] [issue27e] [issue27f] [issue27g] [issue27h] [issue27i] [issue27j] [issue27l] [issue27m] [issue27n] [issue27o] [issue27p] [issue27q] [issue27r] [issue27s] [issue27t] [issue27u] [issue27v] [issue27w] [issue27x] [issue27y] [issue27z] [issue27z2] [issue27z3] [issue27z4] [issue27z5] [nsys-campaign] [campaign-ab] [issue15] [tests] [tests-large] [tests-lanes] [multi] [tests-coop] [tests-lazy] [run] [bench-small] [bench-coop] [bench-bin] [ncu] [observe] [sweep] [resume] [bench-full]
#   bench-ab: gpu-bench vs gpu-bench-old, alternated, best of 3.
# Writes logs and JSON lines to $OUT (or ./gpu-out).
# Exits non-zero if any step failed, a test failed, or a comparison printed DIFFERS/differs.
set -uo pipefail
export SILO_REQUIRE_CUDA=1   # no GPU → the tests fail instead of skipping
out=${OUT:-gpu-out}; mkdir -p "$out"
fail=0
check() { local rc=$?; if [ $rc -ne 0 ]; then echo "FAILED ($1): exit $rc" | tee -a "$out/failures.log"; fail=1; fi; }
# A part's deadline (lease S: S seconds from now); bound T: T seconds or what is left of it (at
# least 1); enough T: whether T seconds are left.
lease() { deadline=$(( $(date +%s) + $1 )); }
bound() { local l=$(( deadline - $(date +%s) )); [ $l -lt $1 ] && echo $(( l > 1 ? l : 1 )) || echo $1; }
enough() { [ $(( deadline - $(date +%s) )) -ge $1 ]; }
# ab_old_new NAME DIR "grains width steps tiles"…: .gpu/gpu-bench-old against .gpu/gpu-bench on
# the settled states DIR/state-GRAINS.json, alternated three rounds, into DIR/NAME.json (one
# line a run) and DIR/NAME.log, while the deadline allows.
ab_old_new() {
  local name=$1 d=$2 r b g; shift 2
  local systems=("$@")
  for r in 1 2 3; do
    for b in ./.gpu/gpu-bench-old ./.gpu/gpu-bench; do
      for g in "${systems[@]}"; do
        set -- $g
        [ -f "$d/state-$1.json" ] && [ -x $b ] || continue
        enough 25 || continue
        printf '{"bin":"%s","round":%d,"run":' "${b##*/}" $r >> "$d/$name.json"
        timeout $(bound 90) $b --grains $1 --width $2 --steps $3 --tile $4 --relax 20000 --state "$d/state-$1.json" >> "$d/$name.json" 2>> "$d/$name.log"; check "$name $b $1×$4"
        echo "}" >> "$d/$name.json"
      done
    done
  done
  grep -hE "particle-steps" "$d/$name.log" | cut -c1-160 | tail -4
}
# suites TAG [VAR=VALUE…]: the physics suite (CUDA against the CPU) and silo_cuda's own GPU tests
# at once on the card, under those variables, into $w/testsTAG.log and $w/tests-libTAG.log; the
# summary appended to $w/suites.txt. PHYSICS_ARGS (default none): the physics tests' filter.
suites() {
  local tag=$1 t0 p1 p2 f; shift
  t0=$(date +%s)
  env "$@" SILO_TEST_BACKENDS=cuda timeout $(bound 240) ./.gpu/physics --test-threads 8 ${PHYSICS_ARGS:-} > "$w/tests$tag.log" 2>&1 & p1=$!
  env "$@" timeout $(bound 240) ./.gpu/silo_cuda-lib --test-threads 4 > "$w/tests-lib$tag.log" 2>&1 & p2=$!
  wait $p1; check "physics$tag $*"
  wait $p2; check "silo_cuda lib$tag $*"
  echo "suites at once ($*): $(( $(date +%s) - t0 )) s" | tee -a "$w/suites.txt"
  for f in tests$tag tests-lib$tag; do echo "$f: $(grep -E '^test result' "$w/$f.log" | tail -1)"; grep -E "FAILED|panicked" "$w/$f.log" | head -4; done | tee -a "$w/suites.txt"
}
# bare_rate NAME: one 96 000-grain silo (24 settled 4 000-grain columns, $w/state-4000.json, side
# by side in one silo) against 24 silos of them, alternated three rounds, into $w/NAME.json/.log.
bare_rate() {
  local r how
  for r in 1 2 3; do
    for how in "--tile 24" "--copies 24"; do
      enough 15 || continue
      printf '{"how":"%s","round":%d,"run":' "$how" $r >> "$w/$1.json"
      timeout $(bound 40) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 5000 $how --relax 20000 --state "$w/state-4000.json" >> "$w/$1.json" 2>> "$w/$1.log"; check "$1 $how"
      echo "}" >> "$w/$1.json"
    done
  done
  grep -hE "particle-steps" "$w/$1.log" | cut -c1-160
}
# device_info: the card, its driver and clocks into $w/device.txt.
device_info() {
  nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv > "$w/device.txt" 2>&1
}
# one_build: .gpu/silo-one, the staged silo with every observation on one stream
# (SILO_CUDA_OBSERVE_STREAMS=1).
one_build() {
  printf '#!/bin/sh\nSILO_CUDA_OBSERVE_STREAMS=1 exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-one; chmod +x ./.gpu/silo-one
}
# packed_build: .gpu/silo-packed, the staged silo with downloads gathered on the GPU
# (SILO_CUDA_DOWNLOAD=packed).
packed_build() {
  printf '#!/bin/sh\nSILO_CUDA_DOWNLOAD=packed exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-packed; chmod +x ./.gpu/silo-packed
}
# order_build: .gpu/silo-order, the staged silo with the step kernels in schedule order and
# dem_step's prefetches (SILO_CUDA_ORDER=1 SILO_CUDA_PREFETCH=1).
order_build() {
  printf '#!/bin/sh\nSILO_CUDA_ORDER=1 SILO_CUDA_PREFETCH=1 exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-order; chmod +x ./.gpu/silo-order
}
# keep_build: .gpu/silo-keep, the staged silo with compaction off (SILO_CUDA_COMPACT=0).
keep_build() {
  printf '#!/bin/sh\nSILO_CUDA_COMPACT=0 exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-keep; chmod +x ./.gpu/silo-keep
}
# runner_test: the runner's GPU test (several_gpus) into $w/tests-runner.log, while time allows.
runner_test() {
  if [ -x ./.gpu/runner ] && enough 60; then
    timeout $(bound 120) ./.gpu/runner several_gpus > "$w/tests-runner.log" 2>&1; check "runner several_gpus"
    grep -E "^test result" "$w/tests-runner.log" | tee -a "$w/suites.txt"
  fi
}
# same_tables A B: every Parquet file under campaign folder A compared with B's, byte for byte,
# into $w/campaign.log; a failure if none was found or any differs.
same_tables() {
  local n=0 d=0 f
  for f in $(cd "$1" && find . -name '*.parquet' | sort); do
    n=$((n+1)); cmp -s "$1/$f" "$2/$f" || { d=$((d+1)); echo "campaign: $f differs ($1 / $2)" >> "$w/campaign.log"; }
  done
  echo "campaign: $n Parquet files compared (${1##*/} against ${2##*/}), $d differ" | tee -a "$w/campaign.log"
  [ $n -gt 0 ] && [ $d -eq 0 ] || { echo "FAILED (campaign): tables of ${1##*/} and ${2##*/}" | tee -a "$out/failures.log"; fail=1; }
}
# begin_part NAME SECONDS: a part's folder $w = $out/NAME, its deadline, and its card.
begin_part() {
  w="$out/$1"; mkdir -p "$w"
  lease $2
  device_info
}
# campaign_round DIR "BUILDS" SECONDS: the campaign by each build into $w/DIR (campaign-ab),
# the builds sharing SECONDS (or what is left of them), the log in $w/part-DIR.txt.
campaign_round() {
  local k=$(echo $2 | wc -w)
  OUT="$w" CAMPAIGN_DIR="$w/$1" CAMPAIGN_BINS="$2" CAMPAIGN_TIMEOUT=$(( $(bound $3) / k )) bash "$0" campaign-ab > "$w/part-$1.txt" 2>&1; check "campaign round $1"
}
# settle_4000 TAG: one settled 4 000-grain column (the benches' state) into $w/state-4000.json.
settle_4000() {
  enough 60 && { timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --settle 0.5 --steps 100 --state "$w/state-4000.json" > /dev/null 2>> "$w/settle.log"; check "$1 settle"; }
}
# ab_tiled NAME VAR=A,B TILES…: one settled 64 000-grain column, then gpu-bench --ab on each
# number of tiled copies of it in one silo (2 000 steps after 20 000 of relaxation), while the
# deadline allows, into $w/NAME.json and $w/NAME.log.
ab_tiled() {
  local name=$1 ab=$2 t; shift 2
  enough 120 || return 0
  timeout $(bound 120) ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.0 --steps 100 --state "$w/state-64000.json" > /dev/null 2>> "$w/settle.log"; check "$name settle 64000"
  for t in "$@"; do
    [ -f "$w/state-64000.json" ] && enough 40 || continue
    timeout $(bound 100) ./.gpu/gpu-bench --grains 64000 --width 80 --steps 2000 --tile $t --relax 20000 --state "$w/state-64000.json" --ab $ab >> "$w/$name.json" 2>> "$w/$name.log"; check "$name x$t"
  done
  rm -f "$w/state-64000.json"
}
# ab_copies NAME VAR=A,B "COPIES STEPS"…: gpu-bench --ab on that many copies of the settled
# 4 000-grain state, each while the deadline allows, into $w/NAME.json and $w/NAME.log.
ab_copies() {
  local name=$1 ab=$2 c; shift 2
  for c in "$@"; do
    set -- $c
    enough 20 || continue
    timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps $2 --copies $1 --state "$w/state-4000.json" --ab $ab >> "$w/$name.json" 2>> "$w/$name.log"; check "$name ×$1"
  done
  grep -hE "^ab .* round 3" "$w/$name.log" | cut -c1-150
}
nvidia-smi -L | tee "$out/device.txt"
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv >> "$out/device.txt"
for what in "$@"; do
  case $what in
    issue15)
      # Everything issue 15 still needs from a card, most valuable first, each part bounded so
      # the whole ends inside one 600 s lease: the launch paths timed (bench-coop, bench-bin),
      # their physics tests (tests-coop, tests-lazy), then Nsight Compute (ncu). The parts'
      # files go into one archive, $OUT/issue15.tgz (the device tool returns at most 8 files).
      w="$out/issue15"; mkdir -p "$w"
      part() { local t=$1; shift; OUT="$w" timeout "$t" bash "$0" "$@" > "$w/part-$1.txt" 2>&1; check "issue15 $1"; }
      # ISSUE15_PARTS (default all five) picks parts for a shorter lease, in this order.
      want=" ${ISSUE15_PARTS:-bench-coop tests-coop bench-bin tests-lazy ncu} "
      on() { [[ $want == *" $1 "* ]]; }
      on bench-coop && part 110 bench-coop
      on tests-coop && TEST_TIMEOUT=100 part 130 tests-coop
      on bench-bin && part 90 bench-bin
      on tests-lazy && TEST_TIMEOUT=100 part 130 tests-lazy
      on ncu && part 120 ncu
      grep -hE "^ab|tiled|test result|FAILED|passed|ncu:" "$w"/part-*.txt | cut -c1-200
      tar czf "$out/issue15.tgz" -C "$out" issue15 && rm -rf "$w" ;;
    issue27)
      # Everything issue 27 needs from one lease, most valuable first, each part bounded by what
      # is left of ISSUE27_SECONDS (default 560) so the archive is always written, returned as
      # $OUT/issue27.tgz: the staged build against the previous one (.gpu/gpu-bench-old) on the
      # same settled states, alternated three rounds (ab27.json: one line a run; the same
      # kinetic energy = the same trajectory); the physics tests on the default paths and on the
      # large systems' path (tests.log, tests-large.log); the new build's settings by size
      # (ab-settings.json, gpu-bench --ab); Nsight Compute on four launches of each step kernel
      # of the 1 024 000-grain system (ncu27.txt); the tests with 4 threads a grain if time is left.
      w="$out/issue27"; mkdir -p "$w"
      B=./.gpu/gpu-bench; O=./.gpu/gpu-bench-old
      # The new build runs with the by-size choices (auto), which become the defaults once
      # their tests below pass on a card; the old one with its defaults.
      auto=(SILO_CUDA_BIN=auto SILO_CUDA_MAXREG=auto SILO_CUDA_GATHER=auto)
      lease ${ISSUE27_SECONDS:-560}
      # The states, settled once by the staged build: grains, width [cm], settle [s].
      for g in "4000 20 0.5" "16000 40 0.5" "64000 80 1.0"; do
        set -- $g
        timeout $(bound 120) $B --grains $1 --width $2 --settle $3 --steps 100 --state "$w/state-$1.json" > /dev/null 2>> "$w/settle.log"; check "issue27 settle $1"
      done
      # grains, width, timed steps, tiles (64 000 × 16 = 1 024 000 grains, relaxed 20 000 steps).
      systems=("4000 20 20000 1" "16000 40 20000 1" "64000 80 20000 1" "64000 80 2000 16")
      for r in 1 2 3; do
        for b in $O $B; do
          for g in "${systems[@]}"; do
            set -- $g
            enough 30 || continue
            printf '{"bin":"%s","round":%d,"run":' "${b##*/}" $r >> "$w/ab27.json"
            if [ $b = $B ]; then e=("${auto[@]}"); else e=(SILO_CUDA_BIN=); fi
            env "${e[@]}" timeout $(bound 120) $b --grains $1 --width $2 --steps $3 --tile $4 --relax 20000 --state "$w/state-$1.json" >> "$w/ab27.json" 2>> "$w/ab27.log"; check "issue27 ab $b $1×$4"
            echo "}" >> "$w/ab27.json"
          done
        done
      done
      grep -hE "particle-steps" "$w/ab27.log" | cut -c1-160 | tail -8
      # The physics tests (CUDA against the CPU, bitwise) on the by-size paths (their systems are
      # small: ahead gathers), then on the large systems' path forced for every system.
      env "${auto[@]}" SILO_TEST_BACKENDS=cuda timeout $(bound 200) ./.gpu/physics --test-threads 8 2>&1 | tail -30 > "$w/tests.log"; check "issue27 physics (auto: ahead gathers for these sizes)"
      grep -E "test result|FAILED|panicked" "$w/tests.log" | head -5
      env SILO_CUDA_BIN=due SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector SILO_TEST_BACKENDS=cuda timeout $(bound 200) ./.gpu/physics --test-threads 8 2>&1 | tail -30 > "$w/tests-large.log"; check "issue27 physics (large path)"
      grep -E "test result|FAILED|panicked" "$w/tests-large.log" | head -5
      # The new build's choices by size, each against the alternatives (three rounds each).
      ab() { local g=$1 wd=$2 k=$3 t=$4; shift 4
        for v in "$@"; do
          enough 40 || continue
          env "${auto[@]}" timeout $(bound 150) $B --grains $g --width $wd --steps $k --tile $t --relax 20000 --state "$w/state-$g.json" --ab "$v" >> "$w/ab-settings.json" 2>> "$w/ab-settings.log"; check "issue27 --ab $v at $g×$t"
        done; }
      ab 64000 80 2000 16 SILO_CUDA_LANES=1,2,4 SILO_CUDA_MAXREG=80,0,96 SILO_CUDA_GATHER=vector,ahead,scalar SILO_CUDA_BIN=due,every
      ab 4000 20 20000 1 SILO_CUDA_LANES=1,2,4 SILO_CUDA_GATHER=ahead,vector,scalar
      ab 64000 80 20000 1 SILO_CUDA_LANES=1,2,4 SILO_CUDA_GATHER=ahead,vector,scalar SILO_CUDA_BIN=every,due SILO_CUDA_MAXREG=0,80
      ab 64000 80 5000 4 SILO_CUDA_BIN=due,every SILO_CUDA_MAXREG=80,0
      grep -hE "^ab " "$w/ab-settings.log" | cut -c1-200
      # Nsight Compute: four launches of each step kernel, the default path at 1 024 000 grains.
      N=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
      if [ -z "$N" ]; then echo "ncu: not found" | tee "$w/ncu27.txt"; elif enough 60; then
        env "${auto[@]}" timeout $(bound 150) "$N" --clock-control none --profile-from-start off -k regex:"dem_step|dem_build|dem_bin_due" --launch-count 12 \
          --section SpeedOfLight --section MemoryWorkloadAnalysis --section Occupancy --section WarpStateStats --section LaunchStats \
          --metrics dram__bytes_read.sum,dram__bytes_write.sum,lts__t_bytes.sum,gpu__time_duration.sum,l1tex__t_sectors_pipe_lsu_mem_global_op_ld.sum,l1tex__t_requests_pipe_lsu_mem_global_op_ld.sum,l1tex__t_sector_hit_rate.pct \
          $B --grains 64000 --width 80 --tile 16 --relax 2000 --steps 20 --state "$w/state-64000.json" --profile > "$w/ncu27.txt" 2>&1; check "issue27 ncu"
        grep -E "^  dem_[a-z_0-9]+|dram__bytes|gpu__time|DRAM Throughput|Achieved Occupancy|Registers Per|==PROF==|==ERR" "$w/ncu27.txt" | cut -c1-150 | head -60
      fi
      if enough 100; then
        env SILO_CUDA_LANES=4 SILO_CUDA_GATHER=vector SILO_TEST_BACKENDS=cuda timeout $(bound 200) ./.gpu/physics --test-threads 8 2>&1 | tail -30 > "$w/tests-lanes.log"; check "issue27 physics (4 threads a grain)"
        grep -E "test result|FAILED|panicked" "$w/tests-lanes.log" | head -5
      fi
      rm -f "$w"/state-*.json
      tar czf "$out/issue27.tgz" -C "$out" issue27 && rm -rf "$w" ;;
    issue27d)
      # The rebuild at the start of a step (a step's flagged rebuild deferred, as on the CPU),
      # from one lease, each part bounded by what is left of ISSUE27_SECONDS (default 560);
      # returned as $OUT/issue27d.tgz. In order: the physics suite on the default path
      # (tests.log, the new observations_pair test included); that test on the previous build
      # (.gpu/physics-old: it must fail there — the mismatch it catches; tests-old.log, not a
      # failure of this run); the large systems' path (tests-large.log); one kernel a step
      # (SILO_CUDA_FUSED=1: tests-fused.log, ab-fused.json); the previous gpu-bench against this
      # one on the same states, alternated three rounds (ab27d.json); the cooperative kernel's
      # parity and ensemble tests (tests-coop.log).
      w="$out/issue27d"; mkdir -p "$w"
      B=./.gpu/gpu-bench; O=./.gpu/gpu-bench-old
      lease ${ISSUE27_SECONDS:-560}
      SILO_TEST_BACKENDS=cuda timeout $(bound 220) ./.gpu/physics --test-threads 8 2>&1 | tail -30 > "$w/tests.log"; check "issue27d physics (default path)"
      grep -E "test result|FAILED|panicked" "$w/tests.log" | head -8
      if [ -x ./.gpu/physics-old ]; then
        SILO_TEST_BACKENDS=cuda timeout $(bound 60) ./.gpu/physics-old observations_pair --nocapture > "$w/tests-old.log" 2>&1
        echo "previous build, observations_pair: exit $?" | tee -a "$w/tests-old.log"
        grep -E "panicked|left:|right:|after step" "$w/tests-old.log" | head -4 | cut -c1-300
      fi
      # The large systems' path forced on every system (its defaults by size wait on this).
      if enough 150; then
        env SILO_CUDA_BIN=due SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector SILO_TEST_BACKENDS=cuda timeout $(bound 220) ./.gpu/physics --test-threads 8 2>&1 | tail -30 > "$w/tests-large.log"; check "issue27d physics (large path)"
        grep -E "test result|FAILED|panicked" "$w/tests-large.log" | head -8
      fi
      # One kernel a step (SILO_CUDA_FUSED=1): its physics tests, then timed against two kernels
      # a step on the same states (a lone 4 000- and 16 000-grain silo, 16 copies of the first).
      if enough 150; then
        env SILO_CUDA_FUSED=1 SILO_TEST_BACKENDS=cuda timeout $(bound 220) ./.gpu/physics --test-threads 8 2>&1 | tail -30 > "$w/tests-fused.log"; check "issue27d physics (fused)"
        grep -E "test result|FAILED|panicked" "$w/tests-fused.log" | head -8
      fi
      for g in "4000 20" "16000 40"; do
        set -- $g
        enough 60 || continue
        timeout $(bound 60) $B --grains $1 --width $2 --settle 0.5 --steps 100 --state "$w/state-$1.json" > /dev/null 2>> "$w/settle.log"; check "issue27d settle $1"
      done
      for g in "4000 20 20000 1" "16000 40 20000 1" "4000 20 10000 16"; do
        set -- $g
        [ -f "$w/state-$1.json" ] && enough 30 || continue
        timeout $(bound 90) $B --grains $1 --width $2 --steps $3 --copies $4 --state "$w/state-$1.json" --ab SILO_CUDA_FUSED=0,1 >> "$w/ab-fused.json" 2>> "$w/ab-fused.log"; check "issue27d --ab fused $1×$4"
      done
      grep -hE "^ab " "$w/ab-fused.log" | cut -c1-200
      if [ -x $O ]; then
        for g in "4000 20 0.5" "64000 80 1.0"; do
          set -- $g
          [ -f "$w/state-$1.json" ] && continue
          enough 60 || continue
          timeout $(bound 90) $B --grains $1 --width $2 --settle $3 --steps 100 --state "$w/state-$1.json" > /dev/null 2>> "$w/settle.log"; check "issue27d settle $1"
        done
        for r in 1 2 3; do
          for b in $O $B; do
            for g in "4000 20 20000 1" "64000 80 2000 16"; do
              set -- $g
              [ -f "$w/state-$1.json" ] || continue
              enough 25 || continue
              printf '{"bin":"%s","round":%d,"run":' "${b##*/}" $r >> "$w/ab27d.json"
              timeout $(bound 90) $b --grains $1 --width $2 --steps $3 --tile $4 --relax 20000 --state "$w/state-$1.json" >> "$w/ab27d.json" 2>> "$w/ab27d.log"; check "issue27d ab $b $1×$4"
              echo "}" >> "$w/ab27d.json"
            done
          done
        done
        grep -hE "particle-steps" "$w/ab27d.log" | cut -c1-160 | tail -12
      fi
      # The cooperative kernel (opt-in) last.
      if enough 60; then
        env SILO_CUDA_COOP=1 SILO_TEST_BACKENDS=cuda timeout $(bound 120) ./.gpu/physics --test-threads 8 parity:: ensemble:: 2>&1 | tail -20 > "$w/tests-coop.log"; check "issue27d physics parity, ensemble (cooperative)"
        grep -E "test result|FAILED|panicked" "$w/tests-coop.log" | head -8
      fi
      rm -f "$w"/state-*.json
      tar czf "$out/issue27d.tgz" -C "$out" issue27d && rm -rf "$w" ;;
    issue27e)
      # issue27d's parts in one lease of at most ISSUE27_SECONDS (default 570), the three
      # physics suites at once on the one card (each its own process; they are small systems,
      # bound by launches and the CPU reference, so they share the card well): the default path
      # (tests.log), the large systems' path (tests-large.log), one kernel a step (tests-fused.log),
      # and the new observations_pair test on the previous build (tests-old.log: it must fail
      # there). Then the campaign end to end by this build (its timing line: issue 27's
      # unmeasured target), --ab SILO_CUDA_FUSED=0,1, the previous gpu-bench against this one
      # alternated, and the campaign by the previous silo (every table compared byte for byte),
      # each only if it fits. Returned as $OUT/issue27e.tgz.
      w="$out/issue27e"; mkdir -p "$w"
      B=./.gpu/gpu-bench; O=./.gpu/gpu-bench-old
      lease ${ISSUE27_SECONDS:-570}
      t0=$(date +%s)
      SILO_TEST_BACKENDS=cuda timeout $(bound 330) ./.gpu/physics --test-threads 6 > "$w/tests.log" 2>&1 & p1=$!
      env SILO_CUDA_BIN=due SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector SILO_TEST_BACKENDS=cuda timeout $(bound 330) ./.gpu/physics --test-threads 5 > "$w/tests-large.log" 2>&1 & p2=$!
      env SILO_CUDA_FUSED=1 SILO_TEST_BACKENDS=cuda timeout $(bound 330) ./.gpu/physics --test-threads 5 > "$w/tests-fused.log" 2>&1 & p3=$!
      if [ -x ./.gpu/physics-old ]; then
        SILO_TEST_BACKENDS=cuda timeout $(bound 120) ./.gpu/physics-old observations_pair --nocapture > "$w/tests-old.log" 2>&1
        echo "previous build, observations_pair: exit $?" | tee -a "$w/tests-old.log"
        grep -E "panicked|left:|right:|after step" "$w/tests-old.log" | head -4 | cut -c1-300
      fi
      wait $p1; check "issue27e physics (default path)"
      wait $p2; check "issue27e physics (large path)"
      wait $p3; check "issue27e physics (fused)"
      echo "three suites at once: $(( $(date +%s) - t0 )) s" | tee "$w/suites.txt"
      for f in tests tests-large tests-fused; do echo "$f: $(grep -E '^test result' "$w/$f.log" | tail -1)"; grep -E "FAILED|panicked" "$w/$f.log" | head -4; done | tee -a "$w/suites.txt"
      if enough 120; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS=silo CAMPAIGN_TIMEOUT=$(bound 240) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27e campaign"
        grep -E "campaign|stepping" "$w/part-campaign.txt" | cut -c1-400
      fi
      for g in "4000 20" "64000 80"; do
        set -- $g
        enough 60 || continue
        timeout $(bound 60) $B --grains $1 --width $2 --settle 0.5 --steps 100 --state "$w/state-$1.json" > /dev/null 2>> "$w/settle.log"; check "issue27e settle $1"
      done
      for g in "4000 20 20000 1" "4000 20 10000 16"; do
        set -- $g
        [ -f "$w/state-$1.json" ] && enough 30 || continue
        timeout $(bound 90) $B --grains $1 --width $2 --steps $3 --copies $4 --state "$w/state-$1.json" --ab SILO_CUDA_FUSED=0,1 >> "$w/ab-fused.json" 2>> "$w/ab-fused.log"; check "issue27e --ab fused $1×$4"
      done
      grep -hE "^ab " "$w/ab-fused.log" | cut -c1-200
      ab_old_new ab27e "$w" "4000 20 20000 1" "64000 80 2000 16"
      if [ -x ./.gpu/silo-old ] && [ -d "$w/camp/silo" ] && enough 150; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS=silo-old CAMPAIGN_TIMEOUT=$(bound 240) bash "$0" campaign-ab > "$w/part-campaign-ab.txt" 2>&1; check "issue27e campaign-ab"
        grep -E "campaign" "$w/part-campaign-ab.txt" | cut -c1-300
      fi
      rm -rf "$w"/state-*.json "$w/camp"
      tar czf "$out/issue27e.tgz" -C "$out" issue27e && rm -rf "$w" ;;
    issue27f)
      # The final code's checks in one lease of at most ISSUE27_SECONDS (default 440): the
      # physics suite on the default paths (tests.log: auto, one kernel a step for these small
      # systems), the campaign end to end by this silo and by the previous one (.gpu/silo-old;
      # every table compared byte for byte, both timing lines), and the previous gpu-bench
      # against this one at 4 000 and 1 024 000 grains, alternated three rounds (ab27f.json).
      # Returned as $OUT/issue27f.tgz.
      w="$out/issue27f"; mkdir -p "$w"
      B=./.gpu/gpu-bench; O=./.gpu/gpu-bench-old
      lease ${ISSUE27_SECONDS:-440}
      t0=$(date +%s)
      SILO_TEST_BACKENDS=cuda timeout $(bound 300) ./.gpu/physics --test-threads 8 > "$w/tests.log" 2>&1; check "issue27f physics (default paths)"
      echo "suite: $(( $(date +%s) - t0 )) s; $(grep -E '^test result' "$w/tests.log" | tail -1)" | tee "$w/suites.txt"
      grep -E "FAILED|panicked" "$w/tests.log" | head -6
      if enough 140; then
        OUT="$w" CAMPAIGN_BINS="silo silo-old" CAMPAIGN_TIMEOUT=$(( $(bound 240) / 2 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27f campaign"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | cut -c1-400
      fi
      for g in "4000 20" "64000 80"; do
        set -- $g
        enough 50 || continue
        timeout $(bound 60) $B --grains $1 --width $2 --settle 0.5 --steps 100 --state "$w/state-$1.json" > /dev/null 2>> "$w/settle.log"; check "issue27f settle $1"
      done
      ab_old_new ab27f "$w" "4000 20 20000 1" "64000 80 2000 16"
      rm -f "$w"/state-*.json
      tar czf "$out/issue27f.tgz" -C "$out" issue27f && rm -rf "$w" ;;
    issue27g)
      # The first lease of the fourth session, at most ISSUE27_SECONDS (default 540): the
      # campaign end to end by this silo and by the previous one (.gpu/silo-old; tables compared
      # byte for byte, both timing lines); the step kernels' register cap and gathers on an
      # ensemble the campaign's size (24 copies of a settled 4 000-grain silo, 96 000 grains: at
      # the compiler's 104 registers 512 threads fit a multiprocessor, 67 584 the card, so such
      # an ensemble needs 1.4 waves; at 80, 768 a multiprocessor: one wave); one to four threads
      # a grain on a lone 4 000-grain silo (two kernels a step, the lanes kernels' path) and block
      # sizes on both; the
      # physics suite on the defaults; the campaign again without the register cap (SILO_CUDA_MAXREG=0).
      # Returned as $OUT/issue27g.tgz.
      w="$out/issue27g"; mkdir -p "$w"
      B=./.gpu/gpu-bench
      lease ${ISSUE27_SECONDS:-540}
      { command -v nsys ncu; ls -d /usr/local/cuda*/bin /opt/nvidia/nsight* 2>/dev/null; nproc; } > "$w/tools.txt" 2>&1
      OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo silo-old" CAMPAIGN_TIMEOUT=$(( $(bound 240) / 2 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27g campaign"
      grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" 2>/dev/null | cut -c1-400
      rm -rf "$w/camp"
      enough 60 && { timeout $(bound 60) $B --grains 4000 --width 20 --settle 0.5 --steps 100 --state "$w/state-4000.json" > /dev/null 2>> "$w/settle.log"; check "issue27g settle"; }
      if [ -f "$w/state-4000.json" ]; then
        for ab in "SILO_CUDA_MAXREG=0,96,80,72,64" "SILO_CUDA_GATHER=scalar,vector,ahead" "SILO_CUDA_BLOCK=128,64,256"; do
          enough 40 || continue
          timeout $(bound 120) $B --grains 4000 --width 20 --steps 5000 --copies 24 --state "$w/state-4000.json" --ab "$ab" >> "$w/ab-96000.json" 2>> "$w/ab-96000.log"; check "issue27g --ab $ab"
        done
        grep -hE "^ab " "$w/ab-96000.log" | cut -c1-200
        enough 30 && { SILO_CUDA_FUSED=0 timeout $(bound 90) $B --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_LANES=1,2,4 >> "$w/ab-lanes.json" 2>> "$w/ab-lanes.log"; check "issue27g --ab lanes"; }
        enough 30 && { timeout $(bound 90) $B --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_BLOCK=128,64,32 >> "$w/ab-lanes.json" 2>> "$w/ab-lanes.log"; check "issue27g --ab block"; }
        grep -hE "^ab " "$w/ab-lanes.log" | cut -c1-200
      fi
      t0=$(date +%s)
      if enough 200; then
        SILO_TEST_BACKENDS=cuda timeout $(bound 300) ./.gpu/physics --test-threads 8 > "$w/tests.log" 2>&1; check "issue27g physics (default paths)"
        echo "suite: $(( $(date +%s) - t0 )) s; $(grep -E '^test result' "$w/tests.log" | tail -1)" | tee "$w/suites.txt"
        grep -E "FAILED|panicked" "$w/tests.log" | head -6
      fi
      if enough 85; then
        # This silo without the one-wave register cap (auto's choice at 94 500 grains).
        mkdir -p "$w/nocap"
        SILO_CUDA_MAXREG=0 OUT="$w/nocap" CAMPAIGN_BINS=silo CAMPAIGN_TIMEOUT=$(bound 120) bash "$0" campaign-ab > "$w/part-campaign-nocap.txt" 2>&1; check "issue27g campaign nocap"
        grep -hE "^campaign|ensemble of 45 on" "$w/nocap/campaign.log" 2>/dev/null | cut -c1-400
      fi
      rm -f "$w"/state-*.json
      tar czf "$out/issue27g.tgz" -C "$out" issue27g && rm -rf "$w" ;;
    issue27h)
      # The second lease of the fourth session, at most ISSUE27_SECONDS (default 420): the
      # physics suite on the new defaults (4 threads a grain for small systems) with silo_cuda's
      # own GPU tests beside it; threads a grain against size (1–16 copies of a settled
      # 4 000-grain silo, two kernels a step) and against one kernel a step; gathers and lanes
      # on the 96 000-grain ensemble; the campaign by this silo, by it with vector gathers and by
      # the previous silo (tables compared byte for byte); Nsight Compute's DRAM bytes of four
      # step launches at 96 000 grains. Returned as $OUT/issue27h.tgz.
      w="$out/issue27h"; mkdir -p "$w"
      B=./.gpu/gpu-bench
      lease ${ISSUE27_SECONDS:-420}
      suites ""
      enough 60 && { timeout $(bound 60) $B --grains 4000 --width 20 --settle 0.5 --steps 100 --state "$w/state-4000.json" > /dev/null 2>> "$w/settle.log"; check "issue27h settle"; }
      if [ -f "$w/state-4000.json" ]; then
        enough 20 && { timeout $(bound 60) $B --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_FUSED=auto,1 >> "$w/ab-lanes.json" 2>> "$w/ab-lanes.log"; check "issue27h --ab fused"; }
        for c in "1 20000" "2 20000" "4 10000" "8 10000" "16 5000"; do
          set -- $c
          enough 20 || continue
          SILO_CUDA_FUSED=0 timeout $(bound 60) $B --grains 4000 --width 20 --steps $2 --copies $1 --state "$w/state-4000.json" --ab SILO_CUDA_LANES=1,2,4 >> "$w/ab-lanes.json" 2>> "$w/ab-lanes.log"; check "issue27h --ab lanes x$1"
        done
        for ab in "SILO_CUDA_GATHER=scalar,vector" "SILO_CUDA_LANES=1,2"; do
          enough 30 || continue
          timeout $(bound 90) $B --grains 4000 --width 20 --steps 5000 --copies 24 --state "$w/state-4000.json" --ab "$ab" >> "$w/ab-96000.json" 2>> "$w/ab-96000.log"; check "issue27h --ab $ab"
        done
        grep -hE "^ab .* round 3" "$w/ab-lanes.log" "$w/ab-96000.log" | cut -c1-150
      fi
      printf '#!/bin/sh\nSILO_CUDA_GATHER=vector exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-vector; chmod +x ./.gpu/silo-vector
      if enough 150; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo silo-old" CAMPAIGN_TIMEOUT=$(( $(bound 160) / 2 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27h campaign"
      fi
      if [ -d "$w/camp/silo" ] && enough 75; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo-vector silo" CAMPAIGN_SKIP=silo CAMPAIGN_TIMEOUT=$(bound 80) bash "$0" campaign-ab > "$w/part-campaign-vector.txt" 2>&1; check "issue27h campaign vector"
      fi
      grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" 2>/dev/null | cut -c1-400
      rm -rf "$w/camp" ./.gpu/silo-vector
      if command -v ncu > /dev/null && [ -f "$w/state-4000.json" ] && enough 50; then
        timeout $(bound 100) ncu --profile-from-start off --launch-count 4 --kernel-name regex:dem_step --metrics dram__bytes_read.sum,dram__bytes_write.sum,gpu__time_duration.sum,sm__warps_active.avg.pct_of_peak_sustained_active \
          $B --grains 4000 --width 20 --steps 20 --copies 24 --state "$w/state-4000.json" --profile > "$w/ncu.txt" 2>&1; check "issue27h ncu"
        grep -E "dem_step|dram__|gpu__time|warps_active" "$w/ncu.txt" | head -24
      fi
      rm -f "$w"/state-*.json
      tar czf "$out/issue27h.tgz" -C "$out" issue27h && rm -rf "$w" ;;
    issue27i)
      # The bare rate the campaign is held to: one 96 000-grain system (24 settled 4 000-grain
      # columns side by side in one silo 24 × 20 cm wide, relaxed 20 000 steps) against an
      # ensemble of the same 24 columns as 24 silos, alternated three rounds (ab27i.json).
      # Returned as $OUT/issue27i.tgz.
      w="$out/issue27i"; mkdir -p "$w"
      B=./.gpu/gpu-bench
      lease ${ISSUE27_SECONDS:-120}
      timeout $(bound 60) $B --grains 4000 --width 20 --settle 0.5 --steps 100 --state "$w/state-4000.json" > /dev/null 2>> "$w/settle.log"; check "issue27i settle"
      bare_rate ab27i
      rm -f "$w"/state-*.json
      tar czf "$out/issue27i.tgz" -C "$out" issue27i && rm -rf "$w" ;;
    issue27j)
      # For the next lease, at most ISSUE27_SECONDS (default 480): the physics suite and
      # silo_cuda's GPU tests with one kernel a step and 4 threads a grain (SILO_CUDA_FUSED=1:
      # dem_step_fused_l4, never run on a card before); one kernel against two at 4 000, 8 000
      # and 16 000 grains with 4 threads a grain; the bare rate of one 96 000-grain silo against
      # 24 silos (issue27i); the large systems' path at 96 000 grains; the campaign by this silo
      # and by .gpu/silo-old (tables compared, both timing lines: the 2 s batches). Returned as
      # $OUT/issue27j.tgz.
      w="$out/issue27j"; mkdir -p "$w"
      B=./.gpu/gpu-bench
      lease ${ISSUE27_SECONDS:-480}
      # ISSUE27J_SUITES=0: without the suites (issue27l runs them on the defaults).
      [ "${ISSUE27J_SUITES:-1}" = 1 ] && suites -fused-l4 SILO_CUDA_FUSED=1
      enough 60 && { timeout $(bound 60) $B --grains 4000 --width 20 --settle 0.5 --steps 100 --state "$w/state-4000.json" > /dev/null 2>> "$w/settle.log"; check "issue27j settle"; }
      if [ -f "$w/state-4000.json" ]; then
        for c in "1 20000" "2 20000" "4 10000"; do
          set -- $c
          enough 20 || continue
          timeout $(bound 60) $B --grains 4000 --width 20 --steps $2 --copies $1 --state "$w/state-4000.json" --ab SILO_CUDA_FUSED=auto,1 >> "$w/ab-fused-l4.json" 2>> "$w/ab-fused-l4.log"; check "issue27j --ab fused x$1"
        done
        grep -hE "^ab .* round 3" "$w/ab-fused-l4.log" | cut -c1-150
        bare_rate ab-bare
        # The large systems' path (lazy binning, 80 registers, vector gathers) at the campaign's
        # size, where only its parts were timed one by one: against the defaults (auto).
        enough 40 && { timeout $(bound 90) $B --grains 4000 --width 20 --steps 5000 --copies 24 --state "$w/state-4000.json" --ab SILO_CUDA_BIN=auto,due >> "$w/ab-large-96000.json" 2>> "$w/ab-large-96000.log"; check "issue27j --ab bin (auto)"; }
        enough 40 && { SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector timeout $(bound 90) $B --grains 4000 --width 20 --steps 5000 --copies 24 --state "$w/state-4000.json" --ab SILO_CUDA_BIN=every,due >> "$w/ab-large-96000.json" 2>> "$w/ab-large-96000.log"; check "issue27j --ab bin (large path)"; }
        grep -hE "^ab .* round 3" "$w/ab-large-96000.log" | cut -c1-180
      fi
      if enough 150; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo silo-old" CAMPAIGN_TIMEOUT=$(( $(bound 160) / 2 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27j campaign"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-400
      fi
      rm -rf "$w/camp" "$w"/state-*.json
      tar czf "$out/issue27j.tgz" -C "$out" issue27j && rm -rf "$w" ;;
    issue27l)
      # For the next lease, at most ISSUE27_SECONDS (default 530), most valuable first: the physics
      # suite and silo_cuda's GPU tests on the new defaults (one kernel a step with 4 threads a
      # grain for small systems, errors kept per silo) and with two kernels a step
      # (SILO_CUDA_FUSED=0, the path of 16 385 … 81 920 grains); one kernel against two at 4 000
      # grains; the campaign by this silo and by .gpu/silo-old (tables compared; 2 s batches); the
      # bare rate of one 96 000-grain silo against 24 silos; the large systems' path at 96 000
      # grains. Returned as $OUT/issue27l.tgz.
      w="$out/issue27l"; mkdir -p "$w"
      B=./.gpu/gpu-bench
      lease ${ISSUE27_SECONDS:-530}
      suites -default
      enough 150 && suites -two-kernels SILO_CUDA_FUSED=0
      enough 60 && { timeout $(bound 60) $B --grains 4000 --width 20 --settle 0.5 --steps 100 --state "$w/state-4000.json" > /dev/null 2>> "$w/settle.log"; check "issue27l settle"; }
      if [ -f "$w/state-4000.json" ]; then
        enough 20 && { timeout $(bound 60) $B --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_FUSED=0,auto >> "$w/ab-fused.json" 2>> "$w/ab-fused.log"; check "issue27l --ab fused"; }
        grep -hE "^ab .* round 3" "$w/ab-fused.log" | cut -c1-150
      fi
      if enough 150; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo silo-old" CAMPAIGN_TIMEOUT=$(( $(bound 240) / 2 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27l campaign"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-400
      fi
      if [ -f "$w/state-4000.json" ]; then
        bare_rate ab-bare
        enough 40 && { timeout $(bound 90) $B --grains 4000 --width 20 --steps 5000 --copies 24 --state "$w/state-4000.json" --ab SILO_CUDA_BIN=auto,due >> "$w/ab-large-96000.json" 2>> "$w/ab-large-96000.log"; check "issue27l --ab bin (auto)"; }
        enough 40 && { SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector timeout $(bound 90) $B --grains 4000 --width 20 --steps 5000 --copies 24 --state "$w/state-4000.json" --ab SILO_CUDA_BIN=every,due >> "$w/ab-large-96000.json" 2>> "$w/ab-large-96000.log"; check "issue27l --ab bin (large path)"; }
        grep -hE "^ab .* round 3" "$w/ab-large-96000.log" | cut -c1-180
      fi
      rm -rf "$w/camp" "$w"/state-*.json
      tar czf "$out/issue27l.tgz" -C "$out" issue27l && rm -rf "$w" ;;
    issue27m)
      # For the next lease, at most ISSUE27_SECONDS (default 530), most valuable first: the physics
      # suite and silo_cuda's GPU tests on the large systems' path forced on every system (lazy
      # binning, 80 registers, vector gathers: the campaign's path since LARGE_ABOVE = 81 920, not
      # run on a card since the per-silo error records); the campaign by this silo, by
      # .gpu/silo-old (build 3134faf: the campaign below the large path, checkpoints written in
      # the point's own thread; tables compared, timing lines) and by this silo with the path
      # below the large one forced (silo-small: the checkpoints' background writes alone); the
      # bare rate of one 96 000-grain silo against 24 silos (both on the large path now);
      # 1 024 000 grains on the defaults (16 tiled 64 000-grain columns). Returned as
      # $OUT/issue27m.tgz.
      w="$out/issue27m"; mkdir -p "$w"
      B=./.gpu/gpu-bench
      lease ${ISSUE27_SECONDS:-530}
      suites -large SILO_CUDA_BIN=due SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector
      if enough 200; then
        printf '#!/bin/sh\nSILO_CUDA_BIN=every SILO_CUDA_MAXREG=0 SILO_CUDA_GATHER=scalar exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-small; chmod +x ./.gpu/silo-small
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo silo-old silo-small" CAMPAIGN_TIMEOUT=$(( $(bound 300) / 3 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27m campaign"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-400
        rm -f ./.gpu/silo-small
      fi
      settle_4000 issue27m
      [ -f "$w/state-4000.json" ] && bare_rate ab-bare
      if enough 150; then
        timeout $(bound 120) $B --grains 64000 --width 80 --settle 1.0 --steps 100 --state "$w/state-64000.json" > /dev/null 2>> "$w/settle.log"; check "issue27m settle 64000"
        [ -f "$w/state-64000.json" ] && enough 40 && { timeout $(bound 90) $B --grains 64000 --width 80 --steps 2000 --tile 16 --relax 20000 --state "$w/state-64000.json" >> "$w/bench-1m.json" 2>> "$w/bench-1m.log"; check "issue27m 1 024 000"; }
        grep -hE "particle-steps" "$w/bench-1m.log" | cut -c1-160
      fi
      rm -rf "$w/camp" "$w"/state-*.json
      tar czf "$out/issue27m.tgz" -C "$out" issue27m && rm -rf "$w" ;;
    issue27n)
      # Programmatic dependent launch of the per-step kernels (SILO_CUDA_PDL=1, never run on a
      # card), at most ISSUE27_SECONDS (default 300): against the defaults at 4 000, 8 000 and
      # 16 000 grains (one kernel a step) and at 24 × 4 000 (the campaign's size: the large path,
      # three kernels a step), kinetic energies to agree to the last digit; the hoisted loads
      # (SILO_CUDA_HOIST=1, never run on a card) the same way at 4 000 … 16 000 grains; then the
      # physics suite and silo_cuda's GPU tests under both; then Nsight Compute's DRAM bytes at
      # 1 024 000 grains on the defaults. Returned as $OUT/issue27n.tgz.
      w="$out/issue27n"; mkdir -p "$w"
      lease ${ISSUE27_SECONDS:-300}
      settle_4000 issue27n
      [ -f "$w/state-4000.json" ] && ab_copies ab-pdl SILO_CUDA_PDL=0,1 "1 20000" "2 20000" "4 10000" "24 5000"
      # The hoisted loads of the small systems' kernels (SILO_CUDA_HOIST=1, never run on a card),
      # alone and with PDL.
      [ -f "$w/state-4000.json" ] && ab_copies ab-hoist SILO_CUDA_HOIST=0,1 "1 20000" "2 20000" "4 10000"
      [ -f "$w/state-4000.json" ] && SILO_CUDA_PDL=1 ab_copies ab-hoist-pdl SILO_CUDA_HOIST=0,1 "1 20000"
      # The suites under both where both benches ran (a launch the driver refuses would show there
      # first); under each alone if that fails and time is left.
      p=0; h=0
      grep -q "SILO_CUDA_PDL=1 round 1" "$w/ab-pdl.log" 2>/dev/null && p=1
      grep -q "SILO_CUDA_HOIST=1 round 1" "$w/ab-hoist.log" 2>/dev/null && h=1
      if [ $p = 1 ] && [ $h = 1 ]; then
        enough 100 && suites -pdl-hoist SILO_CUDA_PDL=1 SILO_CUDA_HOIST=1
        if grep -qE "FAILED|panicked" "$w/tests-pdl-hoist.log" "$w/tests-lib-pdl-hoist.log" 2>/dev/null; then
          enough 200 && suites -hoist SILO_CUDA_HOIST=1
        fi
      elif [ $h = 1 ]; then
        enough 100 && suites -hoist SILO_CUDA_HOIST=1
      elif [ $p = 1 ]; then
        enough 100 && suites -pdl SILO_CUDA_PDL=1
      else
        echo "neither bench ran: the suites skipped" | tee -a "$w/suites.txt"
      fi
      # Nsight Compute on the 1 024 000-grain system on the defaults (16 tiled settled 64 000-grain
      # columns): DRAM bytes of each per-step kernel over 3 steps, beside the byte floor.
      N=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
      if [ -n "$N" ] && enough 200; then
        timeout $(bound 120) ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.0 --steps 100 --state "$w/state-64000.json" > /dev/null 2>> "$w/settle.log"; check "issue27n settle 64000"
        [ -f "$w/state-64000.json" ] && enough 60 && { timeout $(bound 150) "$N" --clock-control none --profile-from-start off --launch-count 9 --kernel-name regex:dem_ \
          --metrics dram__bytes_read.sum,dram__bytes_write.sum,lts__t_bytes.sum,gpu__time_duration.sum,sm__warps_active.avg.pct_of_peak_sustained_active \
          ./.gpu/gpu-bench --grains 64000 --width 80 --steps 20 --tile 16 --relax 2000 --state "$w/state-64000.json" --profile > "$w/ncu-1m.txt" 2>&1; check "issue27n ncu 1m"; }
        grep -E "dem_[a-z_0-9]+|dram__|lts__t_bytes|gpu__time|warps_active|==ERR" "$w/ncu-1m.txt" | cut -c1-160 | head -60
      else
        echo "ncu: not run (not found or no time left)" | tee -a "$w/suites.txt"
      fi
      rm -f "$w"/state-*.json
      tar czf "$out/issue27n.tgz" -C "$out" issue27n && rm -rf "$w" ;;
    issue27o)
      # The final code's small-system defaults (hoisted loads and PDL up to 8 192 grains) against
      # the previous ones (SILO_CUDA_HOIST=0 SILO_CUDA_PDL=0) at 4 000 and 8 000 grains; dem_build
      # and dem_bin_due on a grid of the card's size (SILO_CUDA_STRIDE=1) at 24 × 4 000; two
      # threads a grain against four with both on, at 4 000; the physics suite and
      # silo_cuda's GPU tests on the defaults; Nsight Compute's kernel time of the lone 4 000-grain
      # silo's step, at most ISSUE27_SECONDS (default 330). Returned as $OUT/issue27o.tgz.
      w="$out/issue27o"; mkdir -p "$w"
      lease ${ISSUE27_SECONDS:-330}
      settle_4000 issue27o
      if [ -f "$w/state-4000.json" ]; then
        ab_copies ab-final SILO_CUDA_HOIST+SILO_CUDA_PDL=0+0,auto+auto "1 20000" "2 20000"
        ab_copies ab-stride SILO_CUDA_STRIDE=0,1 "24 5000"
        SILO_CUDA_HOIST=1 SILO_CUDA_PDL=1 ab_copies ab-lanes SILO_CUDA_LANES=4,2 "1 20000"
      fi
      enough 120 && suites -default
      N=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
      if [ -n "$N" ] && [ -f "$w/state-4000.json" ] && enough 40; then
        timeout $(bound 60) "$N" --clock-control none --profile-from-start off --launch-count 6 --kernel-name regex:dem_step \
          --metrics gpu__time_duration.sum,dram__bytes_read.sum,lts__t_bytes.sum,sm__warps_active.avg.pct_of_peak_sustained_active,launch__registers_per_thread \
          ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20 --state "$w/state-4000.json" --profile > "$w/ncu-4000.txt" 2>&1; check "issue27o ncu 4000"
        grep -E "dem_[a-z_0-9]+ \(|gpu__time|registers|warps_active" "$w/ncu-4000.txt" | cut -c1-120 | head -12
      fi
      rm -f "$w"/state-*.json
      tar czf "$out/issue27o.tgz" -C "$out" issue27o && rm -rf "$w" ;;
    issue27x)
      # (Run once, on 942bbf1; level 2 measured slower and has since been removed, so on a later
      # build SILO_CUDA_PREFETCH=2 is refused and this part fails.)
      # After issue27w (SILO_CUDA_ORDER slower everywhere, removed; SILO_CUDA_PREFETCH=1 1.11x at
      # 1 024 000 grains, now auto from 256 000): levels 0, 1 and 2 (2: the first slots' partner
      # rows prefetched too) alternated, best of 3, at 1 024 000, 512 000 and 256 000 grains
      # (tiled settled 64 000-grain columns); the physics suite and silo_cuda's GPU tests with
      # level 2 forced on every system. At most ISSUE27_SECONDS (default 400). Returned as
      # $OUT/issue27x.tgz.
      begin_part issue27x ${ISSUE27_SECONDS:-400}
      ab_tiled prefetch SILO_CUDA_PREFETCH=0,1,2 16 8 4
      grep -hE "^ab .* round 3|tiled" "$w/prefetch.log" | cut -c1-170
      enough 150 && suites -prefetch2 SILO_CUDA_PREFETCH=2
      tar czf "$out/issue27x.tgz" -C "$out" issue27x && rm -rf "$w" ;;
    issue27w)
      # (Run once, on the build of commit 62b0d81 or so; SILO_CUDA_ORDER has since been removed,
      # so on a later build its combinations time PREFETCH alone.)
      # The eleventh session's schedule order (SILO_CUDA_ORDER=1: dem_step and dem_build take
      # each block's grains from a tile of neighbouring cells, so partner rows come from the
      # block's own L1) and dem_step's prefetches (SILO_CUDA_PREFETCH=1: its first list slots into
      # L1, its own state into L2): the four combinations alternated, best of 3, at 1 024 000
      # grains (16 tiled settled 64 000-grain columns), 256 000 (4), 64 000 (1) and the
      # campaign's size (24 tiled 4 000-grain columns in one silo; 24 silos of them); the physics
      # suite and silo_cuda's GPU tests with both forced on every system; then the campaign by
      # this build and silo-order (both on), every table compared. At most ISSUE27_SECONDS
      # (default 560). Returned as $OUT/issue27w.tgz.
      begin_part issue27w ${ISSUE27_SECONDS:-560}
      ab_tiled order SILO_CUDA_ORDER+SILO_CUDA_PREFETCH=0+0,1+0,0+1,1+1 16 4 1
      settle_4000 issue27w
      if [ -f "$w/state-4000.json" ] && enough 40; then
        timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 5000 --tile 24 --relax 20000 --state "$w/state-4000.json" --ab SILO_CUDA_ORDER+SILO_CUDA_PREFETCH=0+0,1+0,0+1,1+1 >> "$w/order.json" 2>> "$w/order.log"; check "issue27w order 4000x24 tiles"
        ab_copies order-copies SILO_CUDA_ORDER+SILO_CUDA_PREFETCH=0+0,1+0,0+1,1+1 "24 5000"
      fi
      grep -hE "^ab .* round 3|tiled" "$w/order.log" | cut -c1-170
      enough 200 && suites -order SILO_CUDA_ORDER=1 SILO_CUDA_PREFETCH=1
      order_build
      if enough 130; then
        campaign_round camp "silo silo-order" $(bound 150)
        [ -d "$w/camp/silo-order" ] && [ -d "$w/camp/silo" ] && same_tables "$w/camp/silo-order" "$w/camp/silo"
      fi
      grep -HE "ensemble of 45 on" "$w"/*campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-760; grep -hE "^campaign" "$w/campaign.log" 2>/dev/null
      rm -rf "$w/camp"
      tar czf "$out/issue27w.tgz" -C "$out" issue27w && rm -rf "$w" ;;
    issue27y)
      # The twelfth session's persistent kernel (SILO_CUDA_PERSIST=1: dem_steps_persist_l4, many
      # steps of the small systems' one-kernel-a-step kernel in one cooperative launch, a grid
      # barrier a step): gpu-bench --ab against a launch a step on the lone settled 4 000-grain
      # column, 2 copies (8 000 grains) and 4 copies (16 000: too many to be resident, so the
      # same path both ways, the control); its block size; then the physics suite and
      # silo_cuda's GPU tests with it forced on every system; then the lone silo again by
      # blocks. At most ISSUE27_SECONDS (default 480). Returned as $OUT/issue27y.tgz.
      begin_part issue27y ${ISSUE27_SECONDS:-480}
      settle_4000 issue27y
      if [ -f "$w/state-4000.json" ]; then
        enough 40 && { timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_PERSIST=0,1 >> "$w/persist.json" 2>> "$w/persist.log"; check "issue27y persist 4000"; }
        ab_copies persist-copies SILO_CUDA_PERSIST=0,1 "2 20000" "4 5000"
        enough 40 && { timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_PERSIST+SILO_CUDA_PERSIST_BLOCK=1+64,1+128,1+256,1+32 >> "$w/persist-block.json" 2>> "$w/persist-block.log"; check "issue27y persist blocks"; }
        grep -hE "^ab .* round 3" "$w/persist.log" "$w/persist-block.log" | cut -c1-200
      fi
      enough 200 && suites -persist SILO_CUDA_PERSIST=1
      tar czf "$out/issue27y.tgz" -C "$out" issue27y && rm -rf "$w" ;;
    issue27z)
      # The persistent kernel keeping each grain's own state in registers across steps
      # (SILO_CUDA_PERSIST_CARRY=1, the default of SILO_CUDA_PERSIST=1), binning at every step or
      # only when a rebuild is due (SILO_CUDA_PERSIST_BIN=every, due: the default), against it
      # loading that state every step (CARRY=0, issue27y's kernel) and a launch a step (PERSIST=0):
      # gpu-bench --ab on the lone settled 4 000-grain column and 2 copies of it; then the physics
      # suite and silo_cuda's GPU tests with the default persistent kernel forced on every system. At most
      # ISSUE27_SECONDS (default 420). Returned as $OUT/issue27z.tgz.
      begin_part issue27z ${ISSUE27_SECONDS:-420}
      settle_4000 issue27z
      if [ -f "$w/state-4000.json" ]; then
        ab=SILO_CUDA_PERSIST+SILO_CUDA_PERSIST_CARRY+SILO_CUDA_PERSIST_BIN=0+1+due,1+0+every,1+1+every,1+1+due
        enough 40 && { timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab $ab >> "$w/carry.json" 2>> "$w/carry.log"; check "issue27z carry 4000"; }
        ab_copies carry-copies $ab "2 20000"
        grep -hE "^ab .* round 3" "$w/carry.log" | cut -c1-200
      fi
      enough 200 && suites -carry SILO_CUDA_PERSIST=1
      rm -f "$w/state-4000.json"
      tar czf "$out/issue27z.tgz" -C "$out" issue27z && rm -rf "$w" ;;
    issue27z2)
      # issue27z's default persistent kernel (carrying, binning when due) with a full cell
      # reported at the rebuild that meets it (the lowest grain of the cell: the same in an
      # ensemble as alone, which issue27z's a_failing_point_does_not_stop_the_others caught), now
      # the default up to 8 192 grains: the physics suite and silo_cuda's GPU tests with
      # SILO_CUDA_PERSIST=1 forced on every system, then gpu-bench --ab SILO_CUDA_PERSIST=0,auto on
      # the lone settled 4 000-grain column and 2 copies. At most ISSUE27_SECONDS (default 330).
      # Returned as $OUT/issue27z2.tgz.
      begin_part issue27z2 ${ISSUE27_SECONDS:-330}
      suites -persist SILO_CUDA_PERSIST=1
      settle_4000 issue27z2
      if [ -f "$w/state-4000.json" ]; then
        enough 40 && { timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_PERSIST=0,auto >> "$w/persist.json" 2>> "$w/persist.log"; check "issue27z2 persist 4000"; }
        ab_copies persist-copies SILO_CUDA_PERSIST=0,auto "2 20000"
        grep -hE "^ab .* round 3" "$w/persist.log" | cut -c1-200
      fi
      rm -f "$w/state-4000.json"
      tar czf "$out/issue27z2.tgz" -C "$out" issue27z2 && rm -rf "$w" ;;
    issue27z3)
      # The thirteenth session's persistent kernel: the rebuild flag carried by the grid barrier
      # (SILO_CUDA_PERSIST_SYNC=vote) and each grain's own state written at the launch's end
      # only (SILO_CUDA_PERSIST_DEFER=1), both the defaults under SILO_CUDA_PERSIST=1; the
      # physics suite and silo_cuda's GPU tests with SILO_CUDA_PERSIST=1 forced on every system
      # (also the full-cell report at the rebuild, issue27z2's, never run), then on the lone
      # settled 4 000-grain column the graph against the four persistent forms (flag/vote ×
      # every step/deferred) and 2 copies graph against persistent. At most ISSUE27_SECONDS
      # (default 420). Returned as $OUT/issue27z3.tgz.
      begin_part issue27z3 ${ISSUE27_SECONDS:-420}
      suites -persist SILO_CUDA_PERSIST=1
      settle_4000 issue27z3
      if [ -f "$w/state-4000.json" ]; then
        enough 60 && { timeout $(bound 90) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_PERSIST+SILO_CUDA_PERSIST_SYNC+SILO_CUDA_PERSIST_DEFER=0+vote+1,1+flag+0,1+vote+0,1+flag+1,1+vote+1 >> "$w/persist.json" 2>> "$w/persist.log"; check "issue27z3 persist 4000"; }
        ab_copies persist-copies SILO_CUDA_PERSIST=0,1 "2 20000"
        grep -hE "^ab .* round 3" "$w/persist.log" | cut -c1-200
      fi
      rm -f "$w/state-4000.json"
      tar czf "$out/issue27z3.tgz" -C "$out" issue27z3 && rm -rf "$w" ;;
    issue27z4)
      # Eight threads a grain (SILO_CUDA_LANES=8: dem_step_l8, dem_step_fused_l8,
      # dem_steps_persist_l8): on the lone settled 4 000-grain column the graph (4 and 8
      # threads a grain) against the persistent kernel (4 threads a grain, 128 a block; 8 threads
      # a grain, 64/128/256 a block), 2 copies graph against persistent with 4 and 8, then the
      # physics suite and silo_cuda's GPU tests with SILO_CUDA_PERSIST=1 SILO_CUDA_LANES=8
      # forced on every system. At most ISSUE27_SECONDS (default 400). Returned as
      # $OUT/issue27z4.tgz.
      begin_part issue27z4 ${ISSUE27_SECONDS:-400}
      settle_4000 issue27z4
      if [ -f "$w/state-4000.json" ]; then
        enough 60 && { timeout $(bound 120) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_PERSIST+SILO_CUDA_LANES+SILO_CUDA_PERSIST_BLOCK=0+4+128,0+8+128,1+4+128,1+8+64,1+8+128,1+8+256 >> "$w/lanes.json" 2>> "$w/lanes.log"; check "issue27z4 lanes 4000"; }
        ab_copies lanes-copies SILO_CUDA_PERSIST+SILO_CUDA_LANES=0+4,1+4,1+8 "2 20000"
        grep -hE "^ab .* round 3" "$w/lanes.log" | cut -c1-200
      fi
      rm -f "$w/state-4000.json"
      suites -persist8 SILO_CUDA_PERSIST=1 SILO_CUDA_LANES=8
      tar czf "$out/issue27z4.tgz" -C "$out" issue27z4 && rm -rf "$w" ;;
    issue27z5)
      # The thirteenth session's defaults: SILO_CUDA_PERSIST=auto, and under auto lanes eight
      # threads a grain (256 a block) where the persistent kernel fits with them, else four (128):
      # the physics suite and silo_cuda's GPU tests on the defaults, then on the lone settled
      # 4 000-grain column and 2 copies gpu-bench --ab SILO_CUDA_PERSIST=0,auto (the graph
      # against the defaults). At most ISSUE27_SECONDS (default 330). Returned as
      # $OUT/issue27z5.tgz.
      begin_part issue27z5 ${ISSUE27_SECONDS:-330}
      suites -defaults
      settle_4000 issue27z5
      if [ -f "$w/state-4000.json" ]; then
        enough 40 && { timeout $(bound 60) ./.gpu/gpu-bench --grains 4000 --width 20 --steps 20000 --state "$w/state-4000.json" --ab SILO_CUDA_PERSIST=0,auto >> "$w/defaults.json" 2>> "$w/defaults.log"; check "issue27z5 defaults 4000"; }
        ab_copies defaults-copies SILO_CUDA_PERSIST=0,auto "2 20000"
        grep -hE "^ab .* round 3" "$w/defaults.log" | cut -c1-220
      fi
      rm -f "$w/state-4000.json"
      tar czf "$out/issue27z5.tgz" -C "$out" issue27z5 && rm -rf "$w" ;;
    issue27v)
      # For the session after the tenth: where a campaign's observing goes (the timing line now
      # splits it: sample steps, those with fields, downloads, the rest) and whether packed
      # downloads (SILO_CUDA_DOWNLOAD=packed: a silo's rows gathered on the GPU, two copies back
      # instead of about 30) win. The physics suite and silo_cuda's GPU tests with packed
      # downloads forced (new test parity::a_download_is_the_same_packed_or_plane_by_plane);
      # then the campaign by this build, silo-packed and silo-one (one observation stream), then
      # this build again, every table compared with this build's. At most ISSUE27_SECONDS
      # (default 480). Returned as $OUT/issue27v.tgz.
      begin_part issue27v ${ISSUE27_SECONDS:-480}
      enough 200 && suites -packed SILO_CUDA_DOWNLOAD=packed
      packed_build; one_build
      if enough 170; then
        campaign_round camp "silo silo-packed silo-one" $(bound 200)
        for b in silo-packed silo-one; do
          [ -d "$w/camp/$b" ] && [ -d "$w/camp/silo" ] && same_tables "$w/camp/$b" "$w/camp/silo"
        done
      fi
      if enough 70; then
        # The first run's logs kept aside (campaign-ab writes the same names).
        for f in campaign-silo.log campaign-silo-run.log; do [ -f "$w/$f" ] && mv "$w/$f" "$w/first-$f"; done
        OUT="$w" CAMPAIGN_DIR="$w/camp2" CAMPAIGN_BINS="silo" CAMPAIGN_TIMEOUT=$(bound 70) bash "$0" campaign-ab > "$w/part-camp2.txt" 2>&1; check "campaign again"
        for f in campaign-silo.log campaign-silo-run.log; do [ -f "$w/$f" ] && mv "$w/$f" "$w/again-$f"; [ -f "$w/first-$f" ] && mv "$w/first-$f" "$w/$f"; done
      fi
      grep -HE "ensemble of 45 on" "$w"/*campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-760; grep -hE "^campaign" "$w/campaign.log"
      rm -rf "$w/camp" "$w/camp2"
      enough 100 && OUT="$w" NSYS_SECONDS=$(bound 100) bash "$0" nsys-campaign > "$w/part-nsys.txt" 2>&1
      tar czf "$out/issue27v.tgz" -C "$out" issue27v && rm -rf "$w" ;;
    nsys-campaign)
      # Nsight Systems (if the machine has it) over a smaller campaign of the same protocol
      # (12 points: μ = 0.4, 0.8; N = 2 000, 4 000; seeds 1–3): every kernel's, copy's and CUDA
      # call's count and total time, to tell where observing goes (the sample steps' reduce and
      # copies, field measurements, downloads) beside the step kernels. Into $OUT/nsys-*.txt.
      if ! command -v nsys > /dev/null; then echo "nsys-campaign: SKIPPED (no nsys here)"; exit 0; fi
      m=$(mktemp -d)
      timeout ${NSYS_SECONDS:-100} nsys profile --trace=cuda --sample=none --cpuctxsw=none -o "$m/prof" \
        ./.gpu/silo run examples/paper/mu.silo --backend cuda --progress never --set 'grains.friction=[0.4,0.8]' \
        --set 'grains.count=[2000,4000]' --set seed=1..=3 --set force_every=1000 --set field_every=20000 \
        --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s' --set 'stage.lower.duration=1 s' \
        --out "$m/run" > "$out/nsys-run.log" 2>&1; check "nsys profile"
      grep -hE "ensemble of" "$m/run/paper_mu/run.log" 2>/dev/null | cut -c1-760 | tee -a "$out/nsys-run.log"
      for r in cuda_gpu_kern_sum cuda_gpu_mem_time_sum cuda_api_sum; do
        [ -f "$m/prof.nsys-rep" ] && timeout 60 nsys stats --report $r --format csv -o "$out/nsys-$r" "$m/prof.nsys-rep" > /dev/null 2>&1
      done
      ls "$out"/nsys-* 2>/dev/null; rm -rf "$m" ;;
    issue27u)
      # The tenth session's observation batch: one buffer of doubles and one of ints for every
      # measurement of a sample step, two copies back, the measurements' kernels on
      # SILO_CUDA_OBSERVE_STREAMS side streams (default 8). The physics tests of parity:: (the
      # measurements against the host path and the CPU, observe_many against observe) with
      # silo_cuda's GPU tests; then the campaign by this build, by .gpu/silo-old (here: the ninth
      # session's final build) and by this build on one stream (silo-one), every table compared
      # with silo-old's. At most ISSUE27_SECONDS (default 230). Returned as $OUT/issue27u.tgz.
      begin_part issue27u ${ISSUE27_SECONDS:-230}
      enough 60 && PHYSICS_ARGS="parity::" suites -parity
      one_build
      if enough 150; then
        campaign_round camp "silo silo-old silo-one" $(bound 200)
        [ -d "$w/camp/silo-one" ] && [ -d "$w/camp/silo-old" ] && same_tables "$w/camp/silo-one" "$w/camp/silo-old"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-560
      fi
      rm -rf "$w/camp"
      tar czf "$out/issue27u.tgz" -C "$out" issue27u && rm -rf "$w" ;;
    issue27t)
      # The final code of the ninth session: a switched-off silo (a failed point's) reads the
      # same state at its own step whichever position buffer the others leave current (new
      # test ensemble::a_switched_off_silo_reads_the_same_however_the_others_step), with the
      # strided flag kernels from 128 000 grains by default: the physics suite and silo_cuda's
      # GPU tests on the defaults; the campaign by this build and .gpu/silo-old, every table
      # compared. At most ISSUE27_SECONDS (default 420). Returned as $OUT/issue27t.tgz.
      begin_part issue27t ${ISSUE27_SECONDS:-420}
      enough 200 && suites -default
      grep -hE "a_switched_off" "$w/tests-default.log" | head -3
      if enough 130; then
        campaign_round camp "silo silo-old" 130
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-560
      fi
      rm -rf "$w/camp"
      tar czf "$out/issue27t.tgz" -C "$out" issue27t && rm -rf "$w" ;;
    issue27s)
      # SILO_CUDA_STRIDE by size, to choose where it is the default (1.04x at 1 024 000 grains on
      # an H100, issue27r; 0.99x at 24 x 4 000 on an H200): 0 against 1 at 64 000 grains and at 2,
      # 4, 8 and 16 tiled settled 64 000-grain columns, alternated, best of 3; the physics suite
      # and silo_cuda's GPU tests with SILO_CUDA_STRIDE=1 forced on every system. At most
      # ISSUE27_SECONDS (default 400). Returned as $OUT/issue27s.tgz.
      begin_part issue27s ${ISSUE27_SECONDS:-400}
      enough 200 && suites -stride SILO_CUDA_STRIDE=1
      if enough 60; then
        timeout $(bound 120) ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.0 --steps 100 --state "$w/state-64000.json" > /dev/null 2>> "$w/settle.log"; check "issue27s settle 64000"
        for t in 1 2 4 8 16; do
          [ -f "$w/state-64000.json" ] && enough 30 || continue
          timeout $(bound 90) ./.gpu/gpu-bench --grains 64000 --width 80 --steps 2000 --tile $t --relax 20000 --state "$w/state-64000.json" --ab SILO_CUDA_STRIDE=0,1 >> "$w/stride.json" 2>> "$w/stride.log"; check "issue27s stride x$t"
        done
        grep -hE "particle-steps" "$w/stride.log" | cut -c1-130
      fi
      rm -f "$w/state-64000.json"
      tar czf "$out/issue27s.tgz" -C "$out" issue27s && rm -rf "$w" ;;
    issue27r)
      # After issue27q (whose physics suite caught a test that downloads an ensemble member's
      # state after its run: a member now leaves at its run's end only where `silo run` asks),
      # at most ISSUE27_SECONDS (default 560): the physics suite with silo_cuda's GPU tests and
      # the runner's GPU test on the defaults; a third round of the campaign (silo-keep,
      # silo-old, silo; every table compared with silo-old's); SILO_CUDA_STRIDE=0,1 at 1 024 000
      # grains (16 tiled settled 64 000-grain columns), alternated, best of 3. Returned as
      # $OUT/issue27r.tgz.
      begin_part issue27r ${ISSUE27_SECONDS:-560}
      keep_build
      enough 200 && suites -default
      runner_test
      if enough 200; then
        campaign_round camp "silo-keep silo-old silo" 200
        [ -d "$w/camp/silo" ] && same_tables "$w/camp/silo" "$w/camp/silo-old"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-560
      fi
      if enough 150; then
        timeout $(bound 120) ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.0 --steps 100 --state "$w/state-64000.json" > /dev/null 2>> "$w/settle.log"; check "issue27r settle 64000"
        [ -f "$w/state-64000.json" ] && enough 30 && { timeout $(bound 120) ./.gpu/gpu-bench --grains 64000 --width 80 --steps 2000 --tile 16 --relax 20000 --state "$w/state-64000.json" --ab SILO_CUDA_STRIDE=0,1 >> "$w/stride-1m.json" 2>> "$w/stride-1m.log"; check "issue27r stride 1m"; }
        grep -hE "particle-steps" "$w/stride-1m.log" | cut -c1-160
      fi
      rm -rf "$w/camp" "$w/state-64000.json" ./.gpu/silo-keep
      tar czf "$out/issue27r.tgz" -C "$out" issue27r && rm -rf "$w" ;;
    issue27q)
      # The campaign's host work off the lockstep (a point leaves its ensemble once it has read
      # its last state, before it writes its files; the tables' periodic rewrite behind the
      # run) and compaction on by default (SILO_CUDA_COMPACT=auto, its CUBIN preloads first run
      # on a card), at most ISSUE27_SECONDS (default 560): the 45-point campaign by this build
      # (silo, first: a fresh machine's cold compute cache), by .gpu/silo-old (31c1e32: neither)
      # and by this build with compaction off (silo-keep: the host changes alone), every table
      # compared with silo-old's; the physics suite with silo_cuda's GPU tests and the runner's
      # GPU test on the defaults; the bare rate of one 96 000-grain silo (the 0.8x bound of
      # issue 27); a second round of the campaign (silo-old, silo) while time is left.
      # Returned as $OUT/issue27q.tgz.
      begin_part issue27q ${ISSUE27_SECONDS:-560}
      keep_build
      if enough 200; then
        campaign_round camp "silo silo-old silo-keep" 240
        [ -d "$w/camp/silo-keep" ] && same_tables "$w/camp/silo-keep" "$w/camp/silo-old"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-560
      fi
      enough 150 && suites -default
      runner_test
      grep -hE "compactions" "$w/tests-default.log" | cut -c1-200 | head -4
      if enough 110; then settle_4000 issue27q; [ -f "$w/state-4000.json" ] && bare_rate bare; fi
      if enough 125; then
        mv "$w/campaign.log" "$w/campaign-round1.log"
        for f in "$w"/campaign-silo*.log; do mv "$f" "${f%.log}-round1.log"; done
        campaign_round camp2 "silo-old silo" 125
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" 2>/dev/null | grep -v point_ | cut -c1-560
      fi
      rm -rf "$w/camp" "$w/camp2" "$w/state-4000.json" ./.gpu/silo-keep
      tar czf "$out/issue27q.tgz" -C "$out" issue27q && rm -rf "$w" ;;
    issue27p)
      # The sweep's group compacted as its points leave (SILO_CUDA_COMPACT; first run on an H100
      # 2026-12-24 with PTX preloads, docs/performance/issue27p_h100/), at most ISSUE27_SECONDS
      # (default 560): the 45-point campaign with auto (silo-auto: rebuilt once a quarter of the
      # grains have left; run first, on a fresh machine's cold compute cache, to see the CUBIN
      # preloads cost the ensemble nothing), with compaction off (silo-keep, the default) and at
      # every point's end (silo-always), one run each, every table compared with silo-keep's; the
      # physics suite (its ensemble tests also on the group compacted at every end) with
      # silo_cuda's GPU tests and the runner's GPU test, under SILO_CUDA_COMPACT=auto; then a
      # second round of the campaign, off then auto, while time is left. Returned as
      # $OUT/issue27p.tgz.
      w="$out/issue27p"; mkdir -p "$w"
      lease ${ISSUE27_SECONDS:-560}
      keep_build
      printf '#!/bin/sh\nSILO_CUDA_COMPACT=auto exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-auto; chmod +x ./.gpu/silo-auto
      printf '#!/bin/sh\nSILO_CUDA_COMPACT=1 exec "$(dirname "$0")/silo" "$@"\n' > ./.gpu/silo-always; chmod +x ./.gpu/silo-always
      if enough 200; then
        OUT="$w" CAMPAIGN_DIR="$w/camp" CAMPAIGN_BINS="silo-auto silo-keep silo-always" CAMPAIGN_TIMEOUT=$(( $(bound 240) / 3 )) bash "$0" campaign-ab > "$w/part-campaign.txt" 2>&1; check "issue27p campaign"
        [ -d "$w/camp/silo-always" ] && same_tables "$w/camp/silo-always" "$w/camp/silo-keep"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" "$w"/campaign-*-run.log 2>/dev/null | grep -v point_ | cut -c1-500
      fi
      enough 150 && suites -auto SILO_CUDA_COMPACT=auto
      if [ -x ./.gpu/runner ] && enough 60; then
        SILO_CUDA_COMPACT=auto timeout $(bound 120) ./.gpu/runner several_gpus > "$w/tests-runner.log" 2>&1; check "runner several_gpus"
        grep -E "^test result" "$w/tests-runner.log" | tee -a "$w/suites.txt"
      fi
      grep -hE "compactions" "$w/tests-auto.log" | cut -c1-200 | head -8
      if enough 130; then
        mv "$w/campaign.log" "$w/campaign-round1.log"
        for f in "$w"/campaign-silo*.log; do mv "$f" "${f%.log}-round1.log"; done
        OUT="$w" CAMPAIGN_DIR="$w/camp2" CAMPAIGN_BINS="silo-keep silo-auto" CAMPAIGN_TIMEOUT=$(( $(bound 130) / 2 )) bash "$0" campaign-ab > "$w/part-campaign2.txt" 2>&1; check "issue27p campaign round 2"
        grep -hE "^campaign|ensemble of 45 on" "$w/campaign.log" 2>/dev/null | grep -v point_ | cut -c1-500
      fi
      rm -rf "$w/camp" "$w/camp2" ./.gpu/silo-keep ./.gpu/silo-auto ./.gpu/silo-always
      tar czf "$out/issue27p.tgz" -C "$out" issue27p && rm -rf "$w" ;;
    campaign-ab)
      # A reproduction ensemble end to end (protocol A of the μ series: 45 points, 94 500
      # grains, every probe, all Parquet), by the staged silo and by .gpu/silo-old (the
      # previous build) when it is there: wall time each, the ensemble's own timing line
      # (stepping / observing / between batches), and every table compared byte for byte.
      # CAMPAIGN_BINS (default "silo silo-old") picks the builds, CAMPAIGN_TIMEOUT bounds each;
      # CAMPAIGN_DIR keeps the results there (a later call with the other build compares them);
      # CAMPAIGN_SKIP names builds of CAMPAIGN_BINS not to run again (their results are there).
      m=${CAMPAIGN_DIR:-$(mktemp -d)}; mkdir -p "$m"
      cargs=(examples/paper/mu.silo --backend cuda --progress never --set 'grains.friction=[0.2,0.4,0.8]'
             --set 'grains.count=[500,1000,2000,3000,4000]' --set seed=1..=3 --set force_every=1000
             --set field_every=20000 --set 'stage.settle.until=kinetic_energy < 1e-6 J or time > 2 s'
             --set 'stage.lower.duration=1 s')
      for b in ${CAMPAIGN_BINS:-silo silo-old}; do
        [ -x ./.gpu/$b ] || continue
        [[ " ${CAMPAIGN_SKIP:-} " == *" $b "* ]] && continue
        t0=$(date +%s.%N)
        timeout ${CAMPAIGN_TIMEOUT:-280} ./.gpu/$b run "${cargs[@]}" --out "$m/$b" > "$out/campaign-$b.log" 2>&1; check "campaign $b"
        echo "campaign $b: $(awk "BEGIN{print $(date +%s.%N) - $t0}") s" | tee -a "$out/campaign.log"
        grep -hE "ensemble of|stepping [0-9]+ %" "$out/campaign-$b.log" | cut -c1-250 | tee -a "$out/campaign.log"
        [ -f "$m/$b/paper_mu/run.log" ] && cp "$m/$b/paper_mu/run.log" "$out/campaign-$b-run.log"
      done
      # The first two builds' tables compared (silo and silo-old unless CAMPAIGN_BINS says).
      set -- ${CAMPAIGN_BINS:-silo silo-old}; c1=${1:-silo}; c2=${2:-silo-old}
      [ -d "$m/$c2" ] || c2=silo-old
      if [ -d "$m/$c2" ] && [ -d "$m/$c1" ] && [ "$c1" != "$c2" ]; then
        n=0; d=0; for f in $(cd "$m/$c1" && find . -name '*.parquet' | sort); do
          n=$((n+1)); cmp -s "$m/$c1/$f" "$m/$c2/$f" || { d=$((d+1)); echo "campaign: $f differs" >> "$out/campaign.log"; }
        done
        echo "campaign: $n Parquet files compared ($c1 against $c2), $d differ" | tee -a "$out/campaign.log"
        [ $d -eq 0 ] || { echo "FAILED (campaign): tables differ" | tee -a "$out/failures.log"; fail=1; }
      fi
      [ -n "${CAMPAIGN_DIR:-}" ] || rm -rf "$m" ;;
    tests-lanes)
      # The per-function parity and the physics tests with 4 threads a grain (SILO_CUDA_LANES=4).
      SILO_CUDA_LANES=4 timeout 60 ./.gpu/silo_cuda-lib 2>&1 | tail -5 | tee -a "$out/tests-lanes.log"; check "silo_cuda-lib (tests-lanes)"
      env SILO_CUDA_LANES=4 SILO_TEST_BACKENDS=cuda timeout ${TEST_TIMEOUT:-400} ./.gpu/physics --test-threads 8 2>&1 | tail -30 | tee -a "$out/tests-lanes.log"; check "physics (tests-lanes)" ;;
    tests-large)
      # The physics tests (CUDA against the CPU, bitwise) on the large systems' path, forced
      # for every system: lazy binning, the register cap, plain gathers.
      env SILO_CUDA_BIN=due SILO_CUDA_MAXREG=80 SILO_CUDA_GATHER=vector SILO_TEST_BACKENDS=cuda timeout ${TEST_TIMEOUT:-400} ./.gpu/physics --test-threads 8 2>&1 | tail -30 | tee -a "$out/tests-large.log"; check "physics (tests-large)" ;;
    tests)
      # The quick per-function parity test first, so a short lease still runs it.
      timeout 60 ./.gpu/silo_cuda-lib --nocapture 2>&1 | tail -40 | tee "$out/tests.log"; check silo_cuda-lib
      SILO_TEST_BACKENDS=cuda timeout 400 ./.gpu/physics --test-threads 8 --nocapture 2>&1 | tail -60 | tee -a "$out/tests.log"; check physics
      # The runner on CUDA: several GPUs (one card named twice) give the tables of one.
      if [ -x ./.gpu/runner ]; then timeout 120 ./.gpu/runner several_gpus --nocapture 2>&1 | tail -8 | tee -a "$out/tests.log"; check runner; fi ;;
    multi)
      # Several GPUs on one card: the sweep run with --gpus 0,0 (two ensembles on the card at
      # once, as if two devices) against --gpus 1; every Parquet table byte for byte, and the
      # manifests naming the device.
      m=$(mktemp -d)
      margs=(crates/silo-runner/tests/fixtures/small_sweep.silo --backend cuda --progress never --ensemble 2
             --set 'grains.count=[120, 160]' --set 'seed=[1, 2, 3]')
      ./.gpu/silo run "${margs[@]}" --gpus 1 --out "$m/one" > "$out/multi.log" 2>&1; check "multi: --gpus 1"
      ./.gpu/silo run "${margs[@]}" --gpus 0,0 --out "$m/two" >> "$out/multi.log" 2>&1; check "multi: --gpus 0,0"
      n=0; for f in $(cd "$m/one" && find . -name '*.parquet' | sort); do
        n=$((n+1)); cmp -s "$m/one/$f" "$m/two/$f" || { echo "multi: $f differs" | tee -a "$out/multi.log"; false; }; check "multi: $f"
      done
      echo "multi: $n Parquet files compared" | tee -a "$out/multi.log"
      grep -h '"device"' "$m"/two/small/point_*/manifest.json | sort | uniq -c | tee -a "$out/multi.log"
      grep -E "over 2 GPUs|GPU 0:" "$out/multi.log" | head -5 ;;
    tests-coop|tests-lazy)
      # The physics tests (CUDA against the CPU, bitwise) on one launch path whatever the
      # defaults: tests-coop with every system on the cooperative kernel, tests-lazy on the
      # graph of per-step kernels with lazy binning (the large systems' path).
      if [ $what = tests-coop ]; then env=(SILO_CUDA_COOP=1); else env=(SILO_CUDA_COOP=0 SILO_CUDA_BIN=due); fi
      env "${env[@]}" SILO_TEST_BACKENDS=cuda timeout ${TEST_TIMEOUT:-220} ./.gpu/physics --test-threads 8 2>&1 | tail -30 | tee -a "$out/$what.log"; check "physics ($what)" ;;
    bench-coop)
      # The cooperative kernel against the graph, and lazy against per-step binning: each
      # column settled once, then the same state timed under each setting, alternated over
      # three rounds (gpu-bench --ab; compare the best of each). Equal kinetic energies at the
      # end of the runs of one system mean the same trajectory on every path.
      B=./.gpu/gpu-bench
      timeout 100 $B --grains 4000 --settle 0.5 --steps 20000 --ab SILO_CUDA_COOP=0,1 >> "$out/bench-coop.json" 2>> "$out/bench-coop.log"; check "bench-coop 4000"
      timeout 100 $B --grains 4000 --settle 0.5 --steps 20000 --ab SILO_CUDA_COOP_BLOCK=32,64,128 >> "$out/bench-coop.json" 2>> "$out/bench-coop.log"; check "bench-coop 4000 blocks"
      timeout 100 $B --grains 16000 --width 40 --settle 0.5 --steps 20000 --ab SILO_CUDA_COOP=0,1 >> "$out/bench-coop.json" 2>> "$out/bench-coop.log"; check "bench-coop 16000"
      timeout 100 $B --grains 64000 --width 80 --settle 0.5 --steps 5000 --ab SILO_CUDA_COOP=0,1 >> "$out/bench-coop.json" 2>> "$out/bench-coop.log"; check "bench-coop 64000"
      timeout 100 $B --grains 64000 --width 80 --settle 0.5 --steps 5000 --ab SILO_CUDA_BIN=every,due >> "$out/bench-coop.json" 2>> "$out/bench-coop.log"; check "bench-bin 64000"
      grep -E "^ab" "$out/bench-coop.log" | cut -c1-220 ;;
    bench-bin)
      # Lazy vs per-step binning at 1 024 000 grains (16 settled 64 000-grain columns side by side).
      timeout 200 ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.5 --tile 16 --relax 20000 --steps 2000 --ab SILO_CUDA_BIN=every,due >> "$out/bench-bin.json" 2>> "$out/bench-bin.log"; check "bench-bin 1M"
      # The step kernels' register cap (more warps per multiprocessor vs spills), lazy binning.
      SILO_CUDA_BIN=due timeout 200 ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.5 --tile 16 --relax 20000 --steps 2000 --ab SILO_CUDA_MAXREG=0,96,80,64 >> "$out/bench-bin.json" 2>> "$out/bench-bin.log"; check "bench-maxreg 1M"
      grep -E "^ab|tiled" "$out/bench-bin.log" | cut -c1-220 ;;
    ncu)
      # Nsight Compute over 20 timed steps of the 1 024 000-grain system (collection only
      # between gpu-bench's cuProfilerStart/Stop): DRAM bytes and time per kernel.
      N=$(command -v ncu || ls /opt/nvidia/nsight-compute/*/ncu 2>/dev/null | head -1)
      if [ -z "$N" ]; then echo "ncu: not found" | tee "$out/ncu.txt"; else
        timeout 110 "$N" --clock-control none --profile-from-start off --launch-count 8 --section SpeedOfLight \
          --section MemoryWorkloadAnalysis --metrics dram__bytes_read.sum,dram__bytes_write.sum,lts__t_bytes.sum,gpu__time_duration.sum \
          ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.0 --tile 16 --relax 2000 --steps 20 --profile > "$out/ncu.txt" 2>&1; check ncu
        grep -E "dem_[a-z_]+|dram__|lts__t_bytes|gpu__time|DRAM Throughput|Memory Throughput|==PROF==|==ERR" "$out/ncu.txt" | cut -c1-160 | head -60
      fi ;;
    run)
      CI=1 timeout 300 ./.gpu/silo run examples/quickstart.silo --backend cuda --out "$out/results" 2>&1 | tail -5 | tee "$out/run.log"; check "run cuda"
      CI=1 timeout 300 ./.gpu/silo run examples/quickstart.silo --backend cpu --threads 16 --out "$out/results-cpu" 2>&1 | tail -3 | tee -a "$out/run.log"; check "run cpu"
      rm -f "$out"/results*/quickstart/*.parquet.tmp* ;;
    resume)
      # A CUDA run killed (SIGKILL) mid-way and resumed from its checkpoint ends with the
      # same tables as an uninterrupted one.
      q=examples/quickstart.silo
      ./.gpu/silo run $q --backend cuda --progress never --checkpoint-every 20000 --out "$out/full" > "$out/resume-full.log" 2>&1; check "resume: full run"
      timeout -s KILL 5 ./.gpu/silo run $q --backend cuda --progress never --checkpoint-every 20000 --out "$out/cut" > "$out/resume-cut.log" 2>&1
      grep -o '"status":"[a-z]*"' "$out/cut/quickstart/manifest.json" | tee -a "$out/resume.log"
      ./.gpu/silo run "$out/cut/quickstart" --resume --backend cuda --progress never > "$out/resume-resumed.log" 2>&1; check "resume: resumed run"
      grep -E "resuming|σ_zz" "$out/resume-resumed.log" "$out/resume-full.log" | tee -a "$out/resume.log"
      for t in forces stress_field summary; do
        cmp -s "$out/full/quickstart/$t.parquet" "$out/cut/quickstart/$t.parquet" && echo "resume: $t.parquet identical" || echo "resume: $t.parquet DIFFERS"
      done | tee -a "$out/resume.log"
      if grep -q DIFFERS "$out/resume.log"; then echo "FAILED (resume): tables differ" | tee -a "$out/failures.log"; fail=1; fi
      rm -rf "$out/full" "$out/cut" ;;
    sweep)
      # 16 seeds × 1 000 grains: one point at a time vs one ensemble; the tables must be equal.
      for k in 1 0; do
        t0=$(date +%s.%N)
        ./.gpu/silo run examples/seeds16.silo --backend cuda --ensemble $k --progress never --out "$out/sweep-e$k" > "$out/sweep-e$k.log" 2>&1; rc=$?
        echo "ensemble=$k: rc $rc in $(awk "BEGIN{print $(date +%s.%N) - $t0}") s" | tee -a "$out/sweep.log"
        [ $rc -eq 0 ] || { echo "FAILED (sweep ensemble=$k): exit $rc" | tee -a "$out/failures.log"; fail=1; }
        grep -E "one ensemble|error" "$out/sweep-e$k.log" | head -3 | tee -a "$out/sweep.log"
      done
      for f in "$out"/sweep-e1/seeds16/point_*/*.parquet; do g=${f/sweep-e1/sweep-e0}; cmp -s "$f" "$g" && echo same || echo differs; done | sort | uniq -c | tee -a "$out/sweep.log"
      if grep -q differs "$out/sweep.log"; then echo "FAILED (sweep): ensemble tables differ" | tee -a "$out/failures.log"; fail=1; fi
      find "$out"/sweep-e* -name "checkpoint.json" -delete ;;
    bench-small)
      timeout 200 ./.gpu/gpu-bench --grains 4000 --settle 1.0 --steps 20000 --observe >> "$out/bench.json" 2>> "$out/bench.log"
      tail -3 "$out/bench.log" ;;
    bench-ab)
      # The staged gpu-bench against gpu-bench-old (the previous kernels, staged beside it),
      # alternated three times; compare the best of each (a ratio on one card in one sitting).
      for r in 1 2 3; do
        for b in gpu-bench-old gpu-bench; do
          [ -x ./.gpu/$b ] || continue
          for g in "4000 20" "64000 80"; do
            set -- $g
            printf '{"bin":"%s","round":%d,"run":' $b $r >> "$out/bench-ab.json"
            timeout 100 ./.gpu/$b --grains $1 --width $2 --settle 0.5 --steps 20000 >> "$out/bench-ab.json" 2>> "$out/bench-ab.log"; check "bench-ab $b $1"
            echo "}" >> "$out/bench-ab.json"
          done
        done
      done
      grep -E "particle-steps" "$out/bench-ab.log" ;;
    observe)
      timeout 200 ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.5 --steps 1000 --observe >> "$out/bench.json" 2>> "$out/bench.log"
      grep -E "observe|particle-steps" "$out/bench.log" ;;
    bench-full)
      (which nsys ncu || true) >> "$out/device.txt"
      timeout 150 ./.gpu/gpu-bench --grains 16000 --width 40 --settle 1.2 --steps 10000 >> "$out/bench.json" 2>> "$out/bench.log"
      timeout 200 ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.5 --steps 5000 >> "$out/bench.json" 2>> "$out/bench.log"
      SILO_CUDA_BLOCK=256 timeout 200 ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.5 --steps 5000 >> "$out/bench-block256.json" 2>> "$out/bench.log"
      timeout 200 ./.gpu/gpu-bench --grains 4000 --ensemble 64 --settle 1.0 --steps 5000 >> "$out/bench.json" 2>> "$out/bench.log"
      timeout 200 ./.gpu/gpu-bench --grains 64000 --width 80 --settle 1.5 --tile 16 --relax 20000 --steps 2000 >> "$out/bench.json" 2>> "$out/bench.log"
      grep -E "particle-steps|tiled" "$out/bench.log" ;;
  esac
done
cat "$out/bench.json" 2>/dev/null
[ $fail -eq 0 ] && echo "gpu-run: all steps passed" || { echo "gpu-run: FAILED"; cat "$out/failures.log"; }
exit $fail
