#!/usr/bin/env bash
# Side-by-side CPU comparison with LAMMPS (docs/performance.md): the same settled column, the
# same law, step and skin, silo with T threads against LAMMPS with T MPI ranks, alternated
# ROUNDS times; prints every run, the best of each and their ratio.
# Usage: scripts/cpu-vs-lammps.sh [GRAINS=4000] [THREADS=2] [ROUNDS=3] [STEPS=20000]
# Needs Debian's `lammps` and `openmpi-bin` (apt-get install lammps openmpi-bin).
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-4000} t=${2:-2} rounds=${3:-3} steps=${4:-20000}
settle=1.0; [ "$n" -le 1000 ] && settle=0.5
cargo build --release -q -p silo-dem --example bench
bench=target/release/examples/bench
dir=target/lammps-bench/n$n
$bench --grains "$n" --settle $settle --steps "$steps" --lammps "$dir" 2>&1 | tail -1
mpi=(mpirun -np "$t"); [ "$(id -u)" = 0 ] && mpi=(mpirun --allow-run-as-root --oversubscribe -np "$t")
best_s=0 best_l=0
for r in $(seq "$rounds"); do
  s=$($bench --grains "$n" --settle $settle --steps "$steps" --threads "$t" 2>/dev/null \
      | python3 -c 'import json,sys; print(json.load(sys.stdin)["particle_steps_per_second"])')
  loop=$(cd "$dir" && "${mpi[@]}" lmp -in in.silo -log none 2>&1 | awk '/^Loop time/ {x=$4} END {print x}')
  l=$(python3 -c "print($n * $steps / $loop)")
  printf 'round %d: silo %.3e  lammps %.3e  ratio %.2f\n' "$r" "$s" "$l" "$(python3 -c "print($s / $l)")"
  best_s=$(python3 -c "print(max($best_s, $s))"); best_l=$(python3 -c "print(max($best_l, $l))")
done
printf 'best of %d: silo %.3e  lammps %.3e  ratio %.2f  (%d grains, %d threads / ranks, %s)\n' \
  "$rounds" "$best_s" "$best_l" "$(python3 -c "print($best_s / $best_l)")" "$n" "$t" \
  "$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
