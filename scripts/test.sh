#!/usr/bin/env bash
# The full test suite, from a fresh clone: set up, then every test.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
[ -x "$HOME/.cargo/bin/cargo" ] && export PATH="$HOME/.cargo/bin:$PATH"
VTI_METEOR_DATA="$(ls -d "$PWD"/.deps/venv/lib/python3*/site-packages/pycocoevalcap/meteor | head -1)"
export VTI_METEOR_DATA
data="${VTI_R2R_CE_DIR:-../shared/data/r2r-ce}"
if [ ! -e "$data/val_seen_gt.json.gz" ]; then
  echo "test: no R2R-CE data in $data (set VTI_R2R_CE_DIR); tests/r2r_ce_data.rs will skip its check" >&2
fi
cargo test --locked
