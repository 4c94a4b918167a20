#!/usr/bin/env bash
# One timed step of `vti train sft` on Qwen3-VL-8B shapes (random weights; the vision tower's 27
# blocks of 1152, text layers of 4096 with 32 heads and 8 KV heads), on synthetic 768x384
# panoramas with their masks: seconds per sample and peak memory (RSS on the CPU, the GPU's
# used memory under CUDA). With --grpo G, then one step of `vti train grpo` from the SFT step's
# checkpoint (one prompt, G completions of at most 150 tokens, LoRA rank 64 as models/README.md
# recommends for the 8B on one GPU): seconds per prompt and peak memory.
#
# Usage: scripts/bench/bench_sft_step.sh [--device cpu|cuda] [--layers N] [--frames N]
#        [--shapes 8b|mid|tiny] [--recompute] [--grpo G]
#   --layers: decoder layers of the 36 (default 2); --frames: keyframes (default 8; the authors
#   train on up to 32); --shapes mid: text 1024 wide, vision 256 wide (activations outweigh the
#   weights, for a CPU check of the memory); tiny: a small model with the same code path;
#   --recompute: block-wise activation recompute.
# The vocabulary is a tokenizer trained on the tours' texts, not Qwen's 151,936 tokens.
set -euo pipefail
cd "$(dirname "$0")/../.."
device=cpu layers=2 frames=8 shapes=8b recompute=() group=0
while [ $# -gt 0 ]; do
  case "$1" in
    --device) device="$2"; shift 2 ;;
    --layers) layers="$2"; shift 2 ;;
    --frames) frames="$2"; shift 2 ;;
    --shapes) shapes="$2"; shift 2 ;;
    --recompute) recompute=(--recompute); shift ;;
    --grpo) group="$2"; shift 2 ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
features=()
[ "$device" = cuda ] && features=(--features cuda)
cargo build --release --quiet "${features[@]}"
vti="$PWD/target/release/vti"
work="$(mktemp -d)"; trap 'rm -rf "$work"' EXIT
cd "$work"
# A route with frames-1 events: walks and turns alternating.
actions=""
for i in $(seq 1 $((frames - 1))); do
  if [ $((i % 2)) = 1 ]; then actions+="1,1,1,1,"; else actions+="2,2,2,"; fi
done
actions+="0"
"$vti" synth --seed 1 --rooms 6 --size 256x384 --hfov 90 --fps 2 --actions "$actions" --views v t.mp4 2>/dev/null \
  | "$vti" keyframes | "$vti" --workdir w render --views v \
  | "$vti" --workdir w describe --speaker builtin --format jsonl > tours.jsonl
if [ "$shapes" = 8b ]; then
  text="\"hidden_size\": 4096, \"intermediate_size\": 12288, \"num_attention_heads\": 32, \"num_key_value_heads\": 8, \"head_dim\": 128, \"mrope_section\": [24, 20, 20]"
  vision="\"hidden_size\": 1152, \"intermediate_size\": 4304, \"num_heads\": 16, \"depth\": 27, \"deepstack_visual_indexes\": [8, 16, 24], \"num_position_embeddings\": 2304, \"out_hidden_size\": 4096"
elif [ "$shapes" = mid ]; then
  text="\"hidden_size\": 1024, \"intermediate_size\": 3072, \"num_attention_heads\": 16, \"num_key_value_heads\": 8, \"head_dim\": 64, \"mrope_section\": [12, 10, 10]"
  vision="\"hidden_size\": 256, \"intermediate_size\": 1024, \"num_heads\": 4, \"depth\": 8, \"deepstack_visual_indexes\": [2, 4, 6], \"num_position_embeddings\": 2304, \"out_hidden_size\": 1024"
else
  text="\"hidden_size\": 64, \"intermediate_size\": 96, \"num_attention_heads\": 4, \"num_key_value_heads\": 2, \"head_dim\": 16, \"mrope_section\": [4, 2, 2]"
  vision="\"hidden_size\": 32, \"intermediate_size\": 48, \"num_heads\": 2, \"depth\": 9, \"deepstack_visual_indexes\": [2, 5, 8], \"num_position_embeddings\": 64, \"out_hidden_size\": 64"
fi
section="$(echo "$text" | sed 's/.*"mrope_section": \(\[[^]]*\]\).*/\1/')"
text="$(echo "$text" | sed 's/, "mrope_section": \[[^]]*\]//')"
cat > config.json <<JSON
{"architectures": ["Qwen3VLForConditionalGeneration"], "model_type": "qwen3_vl",
 "image_token_id": 0, "video_token_id": 0, "vision_start_token_id": 0, "vision_end_token_id": 0,
 "tie_word_embeddings": false,
 "text_config": {$text, "hidden_act": "silu", "initializer_range": 0.02, "max_position_embeddings": 262144,
   "num_hidden_layers": $layers, "rms_norm_eps": 1e-6, "vocab_size": 64,
   "rope_parameters": {"mrope_interleaved": true, "mrope_section": $section, "rope_type": "default", "rope_theta": 5000000}},
 "vision_config": {$vision, "hidden_act": "gelu_pytorch_tanh", "patch_size": 16, "spatial_merge_size": 2,
   "temporal_patch_size": 2}}
JSON
"$vti" train init --config config.json --train-tokenizer tours.jsonl --vocab 400 --out init >/dev/null 2>&1
dtype=f32; [ "$device" = cuda ] && dtype=bf16
watch() {
  peak=/dev/null
  if [ "$device" = cuda ]; then
    peak="$work/gpu-$1.txt"
    (while sleep 0.2; do nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits >> "$peak" 2>/dev/null || true; done) &
    poll=$!
  fi
}
watch sft
start=$(date +%s.%N)
"$vti" --workdir w train sft tours.jsonl --model init --out run --batch 1 --epochs 1 --max-steps 1 \
  --save-every 0 --device "$device" --dtype "$dtype" "${recompute[@]}" 2>/dev/null
end=$(date +%s.%N)
[ "$device" = cuda ] && kill "$poll"
python3 - "$work/run/log.jsonl" "$peak" "$frames" "$layers" "$shapes" "$device" "$start" "$end" "${recompute[*]:-}" <<'PY'
import json, sys
log = [json.loads(l) for l in open(sys.argv[1])]
peak = sys.argv[2]
gpu = max((int(l) for l in open(peak) if l.strip().isdigit()), default=None) if peak != "/dev/null" else None
s = log[-1]
print(f"{sys.argv[5]} shapes, {sys.argv[4]} decoder layers, {sys.argv[3]} frames on {sys.argv[6]}"
      f"{', recompute' if sys.argv[9] else ''}: "
      f"{s['seconds']:.2f} s for the step (1 sample, {s['tokens']} answer tokens, {s['tokens_per_s']:.0f} tokens/s); "
      f"peak RSS {s.get('peak_rss_bytes', 0) / 2**20:.0f} MiB" + (f", GPU {gpu} MiB" if gpu else "")
      + f"; whole command {float(sys.argv[8]) - float(sys.argv[7]):.1f} s")
PY
[ "$group" = 0 ] && exit 0
watch grpo
start=$(date +%s.%N)
"$vti" --workdir w train grpo tours.jsonl --model run/final --out grpo --batch 1 --group "$group" --max-steps 1 \
  --lora-rank 64 --device "$device" --dtype "$dtype" 2>/dev/null
end=$(date +%s.%N)
[ "$device" = cuda ] && kill "$poll"
python3 - "$work/grpo/log.jsonl" "$peak" "$frames" "$layers" "$shapes" "$device" "$start" "$end" "$group" <<'PY'
import json, sys
s = [json.loads(l) for l in open(sys.argv[1])][-1]
peak = sys.argv[2]
gpu = max((int(l) for l in open(peak) if l.strip().isdigit()), default=None) if peak != "/dev/null" else None
print(f"VT-GRPO, {sys.argv[5]} shapes, {sys.argv[4]} decoder layers, {sys.argv[3]} frames on {sys.argv[6]}, "
      f"G = {sys.argv[9]}, LoRA rank 64: {s['seconds']:.2f} s per prompt ({s['rollout_s']:.2f} s of rollouts, "
      f"{s['completion_tokens']:.0f} tokens a completion, {s['tokens_per_s']:.0f} sampled tokens/s); "
      f"peak RSS {s.get('peak_rss_bytes', 0) / 2**20:.0f} MiB" + (f", GPU {gpu} MiB" if gpu else "")
      + f"; whole command {float(sys.argv[8]) - float(sys.argv[7]):.1f} s")
PY
