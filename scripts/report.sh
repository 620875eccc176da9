#!/usr/bin/env bash
# The evaluation report: regenerates every measured number and plot of docs/results.md.
#
#   scripts/report.sh [--quick] [--real DIR] [--retrain] [--work DIR] [STEP...]
#
#   --quick      a smaller run (17 minutes on 2 cores instead of about 3 hours); its
#                numbers go to WORK/results.md and WORK/images/, docs/ is left alone
#   --real DIR   also fit the real photos in DIR (with DIR/scene.json); nothing from them is
#                written into the project but numbers
#   --retrain    first retrain the bundled FabricNet weights (scripts/train-default.sh, about
#                an hour); otherwise the bundled weights are measured as they are
#   --work DIR   where the photos, fits and logs go (default: data/report, or
#                data/report-quick); every step resumes from what is there
#   STEP...      only these steps (default: all, in this order): render generate net
#                eval pareto hard sweep plane rotation degrade scaling real
#
# Do not run it while other work shares the CPU: most tables report seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
quick=0 retrain=0 real="" work="" steps=()
while (($#)); do
  case $1 in
    --quick) quick=1 ;;
    --retrain) retrain=1 ;;
    --real) real=$(cd "${2:?--real needs a folder}" && pwd); shift ;;
    --work) work=${2:?--work needs a folder}; shift ;;
    -h|--help) sed -n '2,19p' "$0"; exit 0 ;;
    -*) echo "report.sh: unknown option $1" >&2; exit 2 ;;
    *) steps+=("$1") ;;
  esac
  shift
done
((${#steps[@]})) || steps=(render generate net eval pareto hard sweep plane rotation degrade scaling real)
if ((quick)); then
  work=${work:-data/report-quick}
else
  work=${work:-data/report}
fi
mkdir -p "$work"
work=$(cd "$work" && pwd)
if ((quick)); then
  results=$work/results.md images=$work/images
  [ -f "$results" ] || cp docs/results.md "$results"
else
  results=$PWD/docs/results.md images=$PWD/docs/images
fi
mkdir -p "$images"
start=$(date +%s)
log() { echo "report: $*" >&2; }

# A Python with matplotlib (numpy and Pillow come with it) for the plots and degradations.
py=python3
if ! python3 -c "import matplotlib, numpy, PIL" 2>/dev/null; then
  if [ ! -x target/report-venv/bin/python ]; then
    log "installing matplotlib into target/report-venv"
    python3 -m venv target/report-venv
    target/report-venv/bin/pip install -q matplotlib
  fi
  py=$PWD/target/report-venv/bin/python
fi

cargo build --release --locked -q
cargo build --release --locked -q -p fabric-model --example sweep_finite --example bench_render
cargo build --release --locked -q -p fabric-net --example bench_net
# A copy of the binary: rebuilding the checkout mid-run must not change what is measured.
# Its commit is recorded when it is copied (a resumed run keeps both).
if [ ! -x "$work/fabricfit" ]; then
  cp target/release/fabricfit "$work/fabricfit"
  git rev-parse --short HEAD > "$work/commit" 2>/dev/null || true
fi

if ((retrain)); then
  log "retraining the bundled FabricNet weights"
  scripts/train-default.sh "$work/train-data"
fi

n() { if ((quick)); then echo "$2"; else echo "$1"; fi; }
for step in "${steps[@]}"; do
  t=$(date +%s)
  log "step $step"
  case $step in
    render)
      RESULTS=$results IMAGES=$images PYTHON=$py scripts/bench-render.sh >/dev/null ;;
    generate)
      RESULTS=$results scripts/bench-generate.sh "$(n 10000 200)" "$work/bench-generate" >/dev/null
      rm -rf "$work/bench-generate" ;;
    net)
      # The bundled weights scored on a freshly generated test set (seed 1001, never trained
      # on), clean and degraded, and FabricNet's speed with 2 threads and with 1.
      "$work/fabricfit" generate "$work/net-test" --count "$(n 1000 100)" --seed 1001 --quiet
      w=assets/fabricnet/default
      "$work/fabricfit" train --evaluate "$work/net-test" --weights $w.safetensors --json --quiet \
        --confusion-png "$images/fabricnet-confusion.png" > "$work/net-clean.json"
      "$work/fabricfit" train --evaluate "$work/net-test" --weights $w.safetensors --degraded \
        --json --quiet > "$work/net-degraded.json"
      scripts/bench-net.sh > "$work/net-speed.txt"
      "$py" scripts/report.py "$work" "$results" "$images" $( ((quick)) && echo --quick) net-section ;;
    eval)
      if ((quick)); then
        COUNT=4 MODES="default no-refine fast no-net best lbfgs" LIMIT_fast=2 LIMIT_best=1 \
          LIMIT_no_net=1 LIMIT_lbfgs=1 scripts/eval-fit.sh "$work/eval-fit" >/dev/null
      else
        COUNT=100 MODES="default no-refine fast no-net best lbfgs" LIMIT_fast=40 LIMIT_best=12 \
          LIMIT_no_net=15 LIMIT_lbfgs=15 scripts/eval-fit.sh "$work/eval-fit" >/dev/null
      fi
      "$py" scripts/report.py "$work" "$results" "$images" $( ((quick)) && echo --quick) eval-section ;;
    real)
      if [ -z "$real" ]; then log "real: no --real DIR given; its section is left as it is"; continue; fi
      "$py" scripts/report.py "$work" "$results" "$images" --real "$real" $( ((quick)) && echo --quick) real ;;
    *)
      # The held-out set the fitting steps share.
      if [ ! -f "$work/eval-fit/set/dataset.json" ]; then
        COUNT=$( ((quick)) && echo 4 || echo 100) MODES=default LIMIT_default=0 \
          scripts/eval-fit.sh "$work/eval-fit" >/dev/null
      fi
      "$py" scripts/report.py "$work" "$results" "$images" $( ((quick)) && echo --quick) "$step" ;;
  esac
  log "step $step done in $(( $(date +%s) - t )) s"
done

secs=$(( $(date +%s) - start ))
"$py" - "$results" "$secs" "$quick" "${steps[*]}" <<'PY'
import os, sys, time
sys.path.insert(0, "scripts")
from fitlib import replace_section
path, secs, quick, steps = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "1", sys.argv[4]
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "")
replace_section(path, "report-run", f"""Last `scripts/report.sh{' --quick' if quick else ''}` run: {time.strftime('%Y-%m-%d', time.gmtime())}
on {os.cpu_count()} cores ({cpu}), steps `{steps}`, {secs / 60:.0f} minutes. Each section
says which step and command measured it.""")
PY
log "done in $((secs / 60)) min: $results, $images"
