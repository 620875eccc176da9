#!/usr/bin/env bash
# Validate glTF files with the Khronos glTF-Validator (npm gltf-validator), installed into
# NODE_DIR (default .node-gltf-validator); prints each report's counts, fails on any error.
# Usage: scripts/validate-gltf.sh OUT/fabric.glb [...]
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { echo "usage: scripts/validate-gltf.sh FILE.glb [...]" >&2; exit 2; }
NODE_DIR=${NODE_DIR:-.node-gltf-validator}
if [ ! -d "$NODE_DIR/node_modules/gltf-validator" ]; then
  npm install --silent --prefix "$NODE_DIR" gltf-validator@2.0.0-dev.3.10 >/dev/null
fi
NODE_PATH="$NODE_DIR/node_modules" node - "$@" <<'JS'
const fs = require("fs");
const validator = require("gltf-validator");
(async () => {
  let failed = false;
  for (const file of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)));
    const i = report.issues;
    console.log(JSON.stringify({file, errors: i.numErrors, warnings: i.numWarnings, infos: i.numInfos, hints: i.numHints,
      messages: i.messages.filter(m => m.severity <= 2).map(m => `${m.code} ${m.pointer || ""}: ${m.message}`)}));
    failed = failed || i.numErrors > 0;
  }
  process.exit(failed ? 1 : 0);
})();
JS
