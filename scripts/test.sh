#!/usr/bin/env bash
# The full test suite, from a fresh clone: set up, then every test.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
data="${VTI_R2R_CE_DIR:-../shared/data/r2r-ce}"
if [ ! -e "$data/val_seen_gt.json.gz" ]; then
  echo "test: no R2R-CE data in $data (set VTI_R2R_CE_DIR); tests/r2r_ce_data.rs will skip its check" >&2
fi
# The committed tiny ONNX models must be what their script writes.
check="target/onnx-fixtures"
rm -rf "$check"
.deps/venv/bin/python scripts/make_onnx_models.py "$check"
for f in tests/fixtures/onnx/*.onnx; do
  cmp -s "$f" "$check/$(basename "$f")" || { echo "test: $f differs from what scripts/make_onnx_models.py writes" >&2; exit 1; }
done
cargo test --locked
