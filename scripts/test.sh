#!/usr/bin/env bash
# The full test suite, from a fresh clone: set up, then every test. Prints its wall time at the
# end (also when a step fails), so runs on different machines can be compared.
set -euo pipefail
trap 'echo "test: $SECONDS s" >&2' EXIT
cd "$(dirname "$0")/.."
bash scripts/setup.sh --cuda
source scripts/setup/env.sh
data="${VTI_R2R_CE_DIR:-../shared/data/r2r-ce}"
if [ ! -e "$data/val_seen_gt.json.gz" ]; then
  echo "test: no R2R-CE data in $data (set VTI_R2R_CE_DIR): its tests are listed as ignored" >&2
fi
# The committed tiny ONNX models must be what their script writes.
check="target/onnx-fixtures"
rm -rf "$check"
.deps/venv/bin/python scripts/fixtures/make_onnx_models.py "$check"
for f in tests/fixtures/onnx/*.onnx; do
  cmp -s "$f" "$check/$(basename "$f")" || { echo "test: $f differs from what scripts/fixtures/make_onnx_models.py writes" >&2; exit 1; }
done
# Everything is built with CUDA (on the CPU, against its link stubs), so that CUDA code cannot
# rot; every test runs on the CPU, the CUDA build's default device.
cargo test --locked --features cuda --no-run
# The GPU bundle (its lean CUDA build shares every dependency just compiled); tests/integration's
# gpu_bundle module checks it and runs its check on the CPU.
bash scripts/gpu/bundle.sh --profile dev
cargo test --locked --features cuda
# The model's and training's tests again through the code path a GPU takes: candle's plain ops
# instead of vti's own CPU kernels.
export VTI_PLAIN_OPS=1
cargo test --locked --features cuda --test qwen3vl_parity
cargo test --locked --features cuda --lib -- vlm:: train::
cargo test --locked --features cuda --test integration -- train:: grpo:: vlm_speaker::
