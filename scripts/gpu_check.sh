#!/usr/bin/env bash
# The checks that need an NVIDIA GPU, as one short run on a lent device machine: build with
# --features cuda, run the Qwen3-VL parity tests on the GPU (tests/qwen3vl_parity.rs, including
# cuda_matches_the_reference), the instruction model against transformers on the whole 8B's
# shapes (random bf16 weights, 32 panorama frames; where this machine has torch), then the
# instruction-model benchmark and one timed SFT step on 8B shapes on the GPU (two layers, then all
# 36 on 32 frames), block-wise recompute on, each followed by one VT-GRPO step (G = 8, LoRA rank
# 64) from its checkpoint: seconds per prompt and peak memory.
#
# Usage: scripts/gpu_check.sh
# Needs cargo, nvcc and the build's system libraries (scripts/setup.sh installs the latter where
# there is network); CUDA_COMPUTE_CAP defaults to 90 (H100/H200).
set -euo pipefail
cd "$(dirname "$0")/.."
export CUDA_COMPUTE_CAP="${CUDA_COMPUTE_CAP:-90}"
if [ -x "$HOME/.cargo/bin/cargo" ]; then export PATH="$HOME/.cargo/bin:$PATH"; fi
cargo test --release --locked --features cuda --test qwen3vl_parity
cargo build --release --locked --features cuda
if python3 -c "import torch, transformers" 2>/dev/null; then
  python3 scripts/bench/bench_vlm_hf.py --vti target/release/vti --device cuda --dtype bf16 --shapes 8b \
    --images 32 --size 768x384 --repeat 1 --rounds 1 --batch 1
else
  echo "gpu_check: no torch and transformers on this machine: the side-by-side 8B run is skipped"
fi
bash scripts/bench/bench_vlm.sh --device cuda --dtype bf16
bash scripts/bench/bench_sft_step.sh --device cuda --layers 2 --frames 8 --recompute --grpo 8
# The full 8B (36 decoder layers) on the authors' 32 frames, with recompute: does it fit one GPU?
bash scripts/bench/bench_sft_step.sh --device cuda --layers 36 --frames 32 --recompute --grpo 8
