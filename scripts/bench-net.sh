#!/usr/bin/env bash
# FabricNet speed on this machine: a training step at batch 32 (forward, backward, AdamW),
# inference of one photo, and each convolution stage (im2col CustomOp against candle's stock
# conv2d), with 2 threads and with 1. Do not run while other work shares the CPU.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --locked -q -p fabric-net --example bench_net
for t in 2 1; do
  echo "== RAYON_NUM_THREADS=$t"
  RAYON_NUM_THREADS=$t target/release/examples/bench_net
done
