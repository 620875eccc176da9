#!/usr/bin/env bash
# A Python venv with Mitsuba 3 for scripts/mitsuba-render.py and scripts/eval-export.sh.
# Usage: scripts/setup-mitsuba.sh [VENV]   (default: .venv-mitsuba in the repository)
# Mitsuba's LLVM variant needs a libLLVM that Dr.Jit can drive: the libLLVM-15 of Debian 12
# aborts at the first render ("Cannot select ... fminimum"); with libllvm19 installed, Dr.Jit
# picks it up by itself.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${1:-.venv-mitsuba}
if ! ls /usr/lib/*/libLLVM-19*.so* >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  echo "installing libllvm19 (Dr.Jit's LLVM back end)" >&2
  apt-get install -y -qq libllvm19 >/dev/null || echo "could not install libllvm19: set DRJIT_LIBLLVM_PATH" >&2
fi
if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/pip" install -q "mitsuba==3.*" numpy
"$VENV/bin/python" -c "import mitsuba as mi; mi.set_variant('llvm_ad_rgb'); print('mitsuba', mi.__version__, 'ready in $VENV')"
