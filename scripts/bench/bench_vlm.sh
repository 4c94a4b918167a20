#!/usr/bin/env bash
# Speed and memory of the instruction model (prefill and decode tokens per second, peak memory).
#
# Usage: scripts/bench/bench_vlm.sh [--device cuda] [--dtype bf16]
#
# Runs examples/bench_vlm.rs on the tiny checkpoint of tests/fixtures/qwen3vl (two 768x384
# panoramas, 64 new tokens), then on Qwen3-VL-8B's shapes with random weights: the whole vision
# tower and embeddings, with 2 and then 4 of the 36 decoder layers, so that the cost of one
# layer can be read off the difference (a full 8B model in f32 does not fit a 24 GiB machine).
# On a GPU, pass --device cuda (a build with --features cuda) to run the full 36 layers too.
set -euo pipefail
cd "$(dirname "$0")/../.."
# Needs only cargo, not the venv or ONNX Runtime, so it skips scripts/setup/env.sh's check: it
# can run on a GPU machine with a Rust toolchain where set-up has not been run.
if [ -x "$HOME/.cargo/bin/cargo" ]; then export PATH="$HOME/.cargo/bin:$PATH"; fi
features=()
if [[ " $* " == *" cuda "* ]]; then features=(--features cuda); fi
cargo build --release --locked --quiet --example bench_vlm "${features[@]}"
bench=target/release/examples/bench_vlm
"$bench" tests/fixtures/qwen3vl/model --images 2 --decode 64 "$@"
for layers in 2 4; do
  "$bench" 8b --text-layers "$layers" --images 1 --decode 8 "$@"
done
if [[ " $* " == *" cuda "* ]]; then
  "$bench" 8b --images 4 --decode 32 "$@"
fi
