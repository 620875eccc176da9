#!/usr/bin/env bash
# Renderer speed versus error: value-only and value+Jacobian renders at 128² and 512² with
# 1, 4, 16 spp against a 256-spp reference. Rewrites the "Renderer" section of
# docs/results.md. Usage: scripts/bench-render.sh [PARAMS.json]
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
touch docs/results.md
python3 - "$section" <<'PY'
import sys, re, pathlib
p = pathlib.Path("docs/results.md")
text = p.read_text()
new = sys.argv[1]
if "<!-- bench-render:start -->" in text:
    text = re.sub(r"<!-- bench-render:start -->.*?<!-- bench-render:end -->", lambda m: new, text, flags=re.S)
else:
    text = (text.rstrip() + "\n\n" + new + "\n").lstrip()
p.write_text(text)
PY
echo "$table"
