#!/usr/bin/env bash
# The main job on the bundled examples, with the embedded defaults: a synthetic room-tour video
# (decoded, tracked, compressed to keyframes, prompts drawn, described: `vti video`), then
# R2R-CE-style episodes with ground-truth actions; one instruction per trajectory on stdout.
set -euo pipefail
cd "$(dirname "$0")/.."
# The README's command, so it sets the machine up (scripts/setup.sh) before building.
bash scripts/setup.sh
source scripts/setup/env.sh
cargo build --release --locked --quiet
vti=target/release/vti
echo "demo: vti video examples/tour/tour.mp4" >&2
"$vti" video examples/tour/tour.mp4
echo "demo: examples/r2r-ce-tiny" >&2
"$vti" dataset import r2r-ce --episodes examples/r2r-ce-tiny/episodes.json --gt examples/r2r-ce-tiny/episodes_gt.json \
  | "$vti" keyframes --preset reference \
  | "$vti" describe
