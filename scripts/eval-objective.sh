#!/usr/bin/env bash
# Is the objective lowest at the truth? 1-D profiles of the loss through the true parameters
# of held-out photos (made by scripts/eval-fit.sh), along every free parameter: where each
# profile's minimum lies, against the Laplace standard error there (fabric_fit::profile).
#
#   scripts/eval-objective.sh [EVAL_DIR] [COUNT] [LOSS FLAGS...]
#       EVAL_DIR: an eval-fit work folder (default data/eval-fit), COUNT photos (default 12)
#       LOSS FLAGS: --lf-size N --lf-spp N --crop-size N --crop-spp N (default: the fit's)
#
# Prints one line per off-centre profile and the share of profiles whose minimum is within
# two standard errors or one grid step of the truth; EVAL_DIR/objective.jsonl keeps them all.
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-data/eval-fit}
COUNT=${2:-12}
shift $(( $# > 2 ? 2 : $# ))
cargo build --release --locked -q -p fabric-fit --example profile_truth
args=()
for ((i = 0; i < COUNT; i++)); do
  ext=png; if (( i % 4 == 3 )); then ext=jpg; fi
  photo=$(printf "%s/photos/%04d.%s" "$WORK" "$i" "$ext")
  truth=$(printf "%s/set/samples/%05d/%08d.json" "$WORK" $((i / 1000)) "$i")
  [ -f "$photo" ] && args+=("$photo" "$truth")
done
target/release/examples/profile_truth "${args[@]}" "$@" --json > "$WORK/objective.jsonl"
python3 - "$WORK/objective.jsonl" <<'PY'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
n = ok = 0
for r in rows:
    for p in r["profiles"]:
        n += 1
        good = abs(p["offset"]) <= max(2 * p["std_error"], p["step"])
        ok += good
        if not good:
            print(f"{r['photo']}: {p['name']} minimum {p['offset']:+.4f} from the truth "
                  f"(σ {p['std_error']:.4f}, step {p['step']:.4f})")
loss = sorted(r["loss"] for r in rows)
print(f"{len(rows)} photos: {ok} of {n} profiles ({100 * ok / max(n, 1):.0f} %) have their minimum "
      f"within 2σ or one step of the truth; median loss at the truth {loss[len(loss) // 2]:.5f}")
PY
