# Sourced by the scripts/eval-*.sh evaluations on synthetic photos (run from the project's
# root): `fit_synthetic_set NAME WORK COUNT SEED SAMPLER_JSON` draws COUNT parameter sets
# with the sampler overrides SAMPLER_JSON and seed SEED into WORK/set, renders each at phone
# resolution (3072², 16 spp, render seed = its index) into WORK/photos, and fits each with
# `--truth` into WORK/fits, one report per line in WORK/fits.jsonl. The first run copies
# this build's binary into WORK (and its commit into WORK/commit), so that a rerun after an
# interruption resumes with the same binary; every step skips what is already there.
fit_synthetic_set() {
  local name=$1 work=$2 count=$3 seed=$4 sampler=$5
  cargo build --release --locked -q
  mkdir -p "$work/photos" "$work/fits"
  if [ ! -x "$work/fabricfit" ]; then
    cp target/release/fabricfit "$work/fabricfit"
    git rev-parse --short HEAD > "$work/commit" 2>/dev/null || true
  fi
  local bin=$PWD/$work/fabricfit
  case $work in /*) bin=$work/fabricfit ;; esac
  echo "$sampler" > "$work/sampler.json"
  "$bin" generate "$work/set" --count "$count" --seed "$seed" --sampler "$work/sampler.json" --quiet
  local out="$work/fits.jsonl" i params photo line
  touch "$out"
  for ((i = 0; i < count; i++)); do
    params=$(printf "%s/set/samples/%05d/%08d.json" "$work" $((i / 1000)) "$i")
    photo=$(printf "%s/photos/%04d.png" "$work" "$i")
    [ -f "$photo" ] || "$bin" render "$params" --size 3072x3072 --spp 16 --seed "$i" -o "$photo" --quiet
    grep -q "\"photo\":\"$photo\"" "$out" && continue
    line=$("$bin" fit "$photo" -o "$work/fits" --truth "$params" --json --quiet) || { echo "$name: $photo failed" >&2; continue; }
    echo "$line" >> "$out"
    echo "$name: $i done"
  done
}
