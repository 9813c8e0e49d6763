#!/usr/bin/env bash
# Builds here what scripts/gpu-run.sh runs on the GPU machine and copies it to .gpu/.
set -euo pipefail
cd "$(dirname "$0")/.."
../shared/tools/stage-gpu -p silo-cuda --example gpu-bench
cp target/release/examples/gpu-bench .gpu/ && strip .gpu/gpu-bench  # also when built earlier
cargo build --release -p silo-cli
cp target/release/silo .gpu/ && strip .gpu/silo
cargo test -p silo-tests -p silo-cuda -p silo-runner --no-run 2>&1 | tail -3
for t in physics silo_cuda runner; do
  f=$(ls -t target/debug/deps/$t-* | grep -v '\.d$' | head -1)
  name=$t; [ $t = silo_cuda ] && name=silo_cuda-lib
  cp "$f" .gpu/$name && strip .gpu/$name
done
# Only what gpu-run.sh uses travels (stage-gpu copies every example it finds).
find .gpu -type f ! -name gpu-bench ! -name gpu-bench-old ! -name silo ! -name silo-old ! -name physics ! -name physics-old ! -name silo_cuda-lib ! -name runner -delete
ls -la .gpu
