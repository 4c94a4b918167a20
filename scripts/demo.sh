#!/usr/bin/env bash
# The main job on the bundled example: R2R-CE-style episodes with ground-truth actions, through
# import, EDTC and the built-in speaker, one instruction per episode on stdout.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
cargo build --release --locked --quiet
vti=target/release/vti
"$vti" dataset import r2r-ce --episodes examples/r2r-ce-tiny/episodes.json --gt examples/r2r-ce-tiny/episodes_gt.json \
  | "$vti" keyframes --preset reference \
  | "$vti" describe
