#!/usr/bin/env bash
# A profile-guided build of fabricfit for this machine: about 5 % faster fits than
# `cargo build --release`, with the same answers bit for bit (docs/results.md, "Rows
# streamed, crops side by side"). Optional: the README's build needs none of it.
#
#   scripts/build-pgo.sh [WORK_DIR]        (default WORK_DIR: ./target/pgo-work)
#
# 1. builds an instrumented binary (target/pgo-gen), 2. runs it on a training workload
# made here, not on any evaluation photo: the bundled sample photo at the default budget
# and at `fast`, and three bundled examples rendered at phone resolution; 3. merges the
# counts and 4. builds target/pgo/release/fabricfit with them. Each build compiles the
# whole workspace (about 12 minutes on 2 cores). It needs `llvm-profdata`, from the
# toolchain's `llvm-tools` component (`rustup component add llvm-tools`).
set -euo pipefail
cd "$(dirname "$0")/.."
WORK=${1:-target/pgo-work}
# The script empties parts of WORK on every run: only a folder it made itself, or a new one.
if [ -d "$WORK" ] && [ -n "$(ls -A "$WORK")" ] && [ ! -f "$WORK/.build-pgo" ]; then
  echo "build-pgo: $WORK holds files this script did not make; give a new folder" >&2
  exit 2
fi
mkdir -p "$WORK"
touch "$WORK/.build-pgo"
WORK=$(cd "$WORK" && pwd)
PROFDATA=$(find "$(rustc --print sysroot)" -name llvm-profdata -type f 2>/dev/null | head -1)
if [ -z "$PROFDATA" ]; then
  rustup component add llvm-tools >&2
  PROFDATA=$(find "$(rustc --print sysroot)" -name llvm-profdata -type f | head -1)
fi
[ -n "$PROFDATA" ] || { echo "build-pgo: llvm-profdata not found (rustup component add llvm-tools)" >&2; exit 1; }
# RUSTFLAGS replaces .cargo/config.toml's flags: the same target CPU, with the profile's.
FLAGS="-C target-cpu=native"
rm -rf "$WORK/profiles" "$WORK/fits"
mkdir -p "$WORK/profiles" "$WORK/fits"
echo "build-pgo: instrumented build" >&2
CARGO_TARGET_DIR=target/pgo-gen RUSTFLAGS="$FLAGS -Cprofile-generate=$WORK/profiles" \
  cargo build --release --locked -q
BIN=target/pgo-gen/release/fabricfit
echo "build-pgo: training workload" >&2
$BIN fit assets/samples/twill.jpg -o "$WORK/fits/default" --quiet
$BIN fit assets/samples/twill.jpg -o "$WORK/fits/fast" --quiet --budget fast
for ex in satin-90 plain twill-90; do
  photo="$WORK/$ex.png"
  [ -f "$photo" ] || $BIN render "assets/examples/$ex.json" --size 3072x3072 --spp 4 --seed 7 -o "$photo" --quiet
  $BIN fit "$photo" -o "$WORK/fits/$ex" --quiet
done
"$PROFDATA" merge -o "$WORK/fabricfit.profdata" "$WORK/profiles"
echo "build-pgo: optimised build" >&2
CARGO_TARGET_DIR=target/pgo RUSTFLAGS="$FLAGS -Cprofile-use=$WORK/fabricfit.profdata" \
  cargo build --release --locked -q
echo "target/pgo/release/fabricfit"
