#!/usr/bin/env bash
# Dataset generation speed at the default view sizes: times `fabricfit generate` for COUNT
# samples (default 10000) into a scratch folder and rewrites the "Generation" section of
# docs/results.md (or $RESULTS). Usage: scripts/bench-generate.sh [COUNT] [SCRATCH_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
count=${1:-10000}
scratch=${2:-$(mktemp -d)/bench-dataset}
cargo build --release >/dev/null
rm -rf "$scratch"
start=$(date +%s.%N)
./target/release/fabricfit generate "$scratch" --count "$count" --seed 1 --quiet
end=$(date +%s.%N)
secs=$(python3 -c "print(f'{$end - $start:.1f}')")
rate=$(python3 -c "print(f'{$count / ($end - $start):.1f}')")
size=$(du -sh "$scratch" | cut -f1)
views=$(python3 -c "import json;v=json.load(open('$scratch/dataset.json'))['views'];print(f\"photo {v['photo_size']} px; whole {v['whole']['size']}² at {v['whole']['spp']} spp; crop {v['crop']['size']}² at {v['crop']['spp']} spp\")")
machine="$(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
section=$(cat <<MD
<!-- bench-generate:start -->
## Generation: samples per second

Measured $(date -u +%Y-%m-%d) on ${machine} with \`scripts/bench-generate.sh ${count}\`
(default cylinder scene and sampler; ${views}; 8-bit sRGB PNG views plus params.json):

| samples | wall time | samples/s | disk |
|---|---|---|---|
| ${count} | ${secs} s | ${rate} | ${size} |
<!-- bench-generate:end -->
MD
)
python3 - "${RESULTS:-docs/results.md}" "$section" <<'PY'
import sys
sys.path.insert(0, "scripts")
from fitlib import replace_section
body = sys.argv[2].split("\n", 1)[1].rsplit("\n", 1)[0]
replace_section(sys.argv[1], "bench-generate", body)
PY
echo "${count} samples in ${secs} s (${rate}/s), ${size} -> $scratch"
