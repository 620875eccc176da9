#!/usr/bin/env bash
# Renderer speed versus error: value-only and value+Jacobian renders at 128² and 512² with
# 1, 4, 16 spp against a 256-spp reference. Rewrites the "Renderer" section of
# docs/results.md (or $RESULTS) and redraws its plot (in docs/images, or $IMAGES).
# Usage: scripts/bench-render.sh [PARAMS.json]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p fabric-model --example bench_render >/dev/null
table=$(./target/release/examples/bench_render "$@")
machine="$(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ *//')"
section=$(cat <<MD
<!-- bench-render:start -->
## Renderer: speed versus error

Measured $(date -u +%Y-%m-%d) on ${machine} with \`scripts/bench-render.sh\` (default
cylinder scene, whole image, median of several runs; error = RMSE of linear values over the
image relative to the mean of a 256-spp reference with another seed).

${table}
<!-- bench-render:end -->
MD
)
RESULTS=${RESULTS:-docs/results.md}
python3 - "$RESULTS" "$section" <<'PY'
import sys
sys.path.insert(0, "scripts")
from fitlib import replace_section
body = sys.argv[2].split("\n", 1)[1].rsplit("\n", 1)[0]
replace_section(sys.argv[1], "bench-render", body)
PY
RESULTS=$RESULTS IMAGES=${IMAGES:-docs/images} ${PYTHON:-python3} scripts/plot-render-bench.py >/dev/null
echo "$table"
