#!/usr/bin/env bash
# The device check, run from the GPU bundle's folder (scripts/gpu/bundle.sh makes it): five parts,
# each under its own time limit, and one Markdown table, printed and written to --out.
#
#   1. CUDA vs CPU: the tiny checkpoint with VTMod describes the bundle's tours on both, in f32
#      and in bf16: the greedy texts must be equal and the tokens' log-probabilities within
#      1e-3 (f32) and 0.1 (bf16) of each other.
#   2. vti vs transformers on the device, the same random tiny checkpoint, f32 and bf16: the
#      greedy texts must be equal.
#   3. Prefill and decode on Qwen3-VL-8B's shapes (random bf16 weights drawn on the GPU by
#      transformers, one 768x384 panorama's 32 frames) beside transformers (sdpa): the ratio.
#   4. One `vti train sft` step on those shapes (recompute, bf16), then one `vti train grpo` step
#      (G = 8, LoRA rank 64): seconds and peak GPU memory.
#   5. `vti serve --device cuda` with 1 and 8 concurrent clients: requests per second.
#
# Usage: ./check.sh [--device cuda|cpu] [--quick] [--out FILE] [--python PY]
#   --device cpu   the same parts on the CPU, where part 1's "device" is the CPU running candle's
#                  plain ops (VTI_PLAIN_OPS=1), the code path CUDA takes; with --quick, parts 3
#                  and 4 use the tiny shapes instead of the 8B's. CI runs `--device cpu --quick`.
#   --out          the table's file (default check-table.md beside this script)
#   --python       the Python with torch, torchvision and transformers (default python3);
#                  without them parts 2 and 3 say "not run", and so does part 4 unless --quick
# Needs nothing but this folder, a driver (for --device cuda), that Python and nvidia-smi.
set -uo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
device=cuda quick=false out="$here/check-table.md" python=python3 part=""
while [ $# -gt 0 ]; do
  case "$1" in
    --device) device="$2"; shift 2 ;;
    --quick) quick=true; shift ;;
    --out) out="$2"; shift 2 ;;
    --python) python="$2"; shift 2 ;;
    --part) part="$2"; work="$3"; shift 3 ;;
    *) echo "check: unknown argument $1" >&2; exit 2 ;;
  esac
done
case "$device" in cuda|cpu) ;; *) echo "check: --device is cuda or cpu" >&2; exit 2 ;; esac
records="$here/records/tours.jsonl"
recwork="$here/records/work"
threads="$(nproc)"

# Part limits, seconds: 7.5 minutes in all, so that the whole check ends within eight on a GPU.
# On the CPU with --quick (a CI machine, busy with other tests) each part may take four times as
# long: the limits are there to stop a hang, not to time the CPU.
limit_of() {
  local s
  case "$1" in
    1) s=45 ;; 2) s=75 ;; 3) s=170 ;; 4) s=110 ;; 5) s=50 ;;
  esac
  if [ "$device" = cpu ] && $quick; then s=$((4 * s)); fi
  echo "$s"
}

row() { printf '| %s | %s | %s |\n' "$1" "$2" "$3"; }

# Whether --python can run the transformers side (its Qwen3-VL processor needs torchvision).
has_torch() {
  if [ "$device" = cuda ]; then
    "$python" -c 'import torch, torchvision, transformers, sys; sys.exit(0 if torch.cuda.is_available() else 1)' 2>/dev/null
  else
    "$python" -c 'import torch, torchvision, transformers' 2>/dev/null
  fi
}

# The tiny checkpoint with VTMod, as one folder.
tiny_checkpoint() {
  local dir="$work/tiny"
  if [ ! -d "$dir" ]; then
    mkdir -p "$dir"
    cp "$here"/tests/fixtures/qwen3vl/model/* "$dir/"
    cp "$here"/tests/fixtures/qwen3vl/vtmod/vp_encoder.pt "$here"/tests/fixtures/qwen3vl/vtmod/vp_adapters.pt "$dir/"
  fi
  echo "$dir"
}

# Part 1: the device against the CPU.
part1() {
  local model other_dev other_env
  model="$(tiny_checkpoint)"
  if [ "$device" = cuda ]; then other_dev=cuda other_env=(); else other_dev=cpu other_env=(VTI_PLAIN_OPS=1); fi
  describe() { # DTYPE DEVICE [ENV...]
    local dtype="$1" dev="$2"; shift 2
    env "$@" "$vti" --workdir "$recwork" describe --speaker vlm --model "$model" --device "$dev" --dtype "$dtype" \
      --logprobs --format jsonl --max-new-tokens 24 --min-new-tokens 24 "$records"
  }
  for dtype in f32 bf16; do
    describe "$dtype" cpu > "$work/p1-cpu-$dtype.jsonl" || return 1
    describe "$dtype" "$other_dev" "${other_env[@]}" > "$work/p1-dev-$dtype.jsonl" || return 1
    python3 - "$work/p1-cpu-$dtype.jsonl" "$work/p1-dev-$dtype.jsonl" "$dtype" "$device" <<'PY' || return 1
import json, sys
a, b = ([json.loads(l) for l in open(p)] for p in sys.argv[1:3])
dtype, device = sys.argv[3], sys.argv[4]
tol = {"f32": 1e-3, "bf16": 0.1}[dtype]
same = all(x["instruction"] == y["instruction"] for x, y in zip(a, b)) and len(a) == len(b)
diff = max(abs(p - q) for x, y in zip(a, b) for p, q in zip(x["speaker"]["logprobs"], y["speaker"]["logprobs"]))
tokens = sum(len(x["speaker"]["logprobs"]) for x in a)
other = "CUDA" if device == "cuda" else "CPU, plain ops (VTI_PLAIN_OPS=1)"
ok = same and diff <= tol
print(f"| 1. {other} vs CPU, {dtype} | {len(a)} tours, {tokens} tokens: greedy texts {'equal' if same else 'DIFFERENT'}, "
      f"max abs logprob difference {diff:.2e} (tolerance {tol:g}) | {'pass' if ok else 'FAIL'} |")
PY
  done
}

# Part 2: vti against transformers on the device, the same tiny checkpoint.
part2() {
  if ! has_torch; then
    row "2. vti vs transformers" "not run: $python has no torch, torchvision and transformers$([ "$device" = cuda ] && echo " with CUDA")" "not run"
    return 0
  fi
  for dtype in f32 bf16; do
    "$python" "$here/scripts/bench/bench_vlm_hf.py" --vti "$vti" --device "$device" --dtype "$dtype" --shapes tiny \
      --images 3 --new-tokens 12 --repeat 1 --rounds 1 --batch 1 --threads "$threads" --keep "$work/hf-$dtype" \
      > "$work/p2-$dtype.out" 2> "$work/p2-$dtype.err" || { tail -3 "$work/p2-$dtype.err" >&2; return 1; }
    if grep -q "greedy texts same" "$work/p2-$dtype.err"; then
      row "2. vti vs transformers, $device, $dtype" "tiny checkpoint, 3 images: greedy texts equal" "pass"
    else
      row "2. vti vs transformers, $device, $dtype" "greedy texts DIFFERENT: $(grep -A2 DIFFERENT "$work/p2-$dtype.err" | tr '\n' ' ')" "FAIL"
    fi
  done
}

# The shapes of parts 3 and 4: the 8B's, or the tiny ones with --quick.
shapes() { if $quick; then echo tiny; else echo 8b; fi; }

# Part 3: speed on those shapes, beside transformers.
part3() {
  if ! has_torch; then
    row "3. prefill and decode" "not run: $python has no torch, torchvision and transformers to draw the checkpoint and run the other side" "not run"
    return 0
  fi
  local shapes args=(--dtype bf16 --images 32 --size 768x384)
  shapes="$(shapes)"
  $quick && args=(--dtype f32 --images 3 --size 256)
  "$python" "$here/scripts/bench/bench_vlm_hf.py" --vti "$vti" --device "$device" --shapes "$shapes" "${args[@]}" \
    --new-tokens 32 --repeat 1 --rounds 1 --batch 1 --threads "$threads" --keep "$work/shapes" \
    > "$work/p3.out" 2> "$work/p3.err" || { tail -3 "$work/p3.err" >&2; return 1; }
  grep "^| $shapes |" "$work/p3.out" | while IFS='|' read -r _ _ side prefill decode command peak _; do
    side="$(echo $side)"
    if [ "$side" = "vti / transformers" ]; then
      row "3. $shapes shapes, $device: $side" "prefill $(echo $prefill), decode $(echo $decode), command $(echo $command)" "measured"
    else
      row "3. $shapes shapes, $device: $side" "prefill $(echo $prefill) s, decode $(echo $decode) tokens/s, command $(echo $command) s, peak RSS $(echo $peak) MiB" "measured"
    fi
  done
}

# The GPU's name, driver and memory, as nvidia-smi says them.
gpu_name() {
  local name
  name="$(nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader 2>/dev/null | head -1)"
  echo "${name:-a GPU nvidia-smi did not name}"
}

# Polls the GPU's used memory into $1 until killed.
poll_gpu() {
  while sleep 0.2; do
    nvidia-smi --query-gpu=memory.used --format=csv,noheader,nounits >> "$1" 2>/dev/null || true
  done
}

# Part 4: one SFT step and one VT-GRPO step, on part 3's checkpoint and its frames (no VTMod),
# or with --quick and no torch on the tiny checkpoint with VTMod and the bundle's tours.
part4() {
  local model data dtype=bf16 what shapes vtmod=()
  shapes="$(shapes)"
  if [ -f "$work/shapes/$shapes/model/config.json" ]; then
    model="$work/shapes/$shapes/model" data="$work/shapes/$shapes/train.jsonl" vtmod=(--vtmod off)
    what="$shapes shapes, $($quick && echo "3 frames of 256x256" || echo "32 frames of 768x384")"
    python3 - "$work/shapes/$shapes/record.jsonl" "$data" <<'PY'
import json, sys
r = json.loads(open(sys.argv[1]).readline())
r["instruction"] = "Walk ahead past the sofa, turn left at the hall and stop by the stairs."
open(sys.argv[2], "w").write(json.dumps(r) + "\n")
PY
  elif $quick; then
    model="$(tiny_checkpoint)" data="$records" what="tiny checkpoint with VTMod, the bundle's tours"
  else
    row "4. train sft / grpo" "not run: the 8B-shape checkpoint comes from part 3, which did not make it" "not run"
    return 0
  fi
  [ "$device" = cpu ] && dtype=f32
  local gpu="$work/gpu-sft.txt" poll
  : > "$gpu"
  [ "$device" = cuda ] && { poll_gpu "$gpu" & poll=$!; }
  "$vti" --workdir "$recwork" train sft "$data" --model "$model" --out "$work/sft" --batch 1 --epochs 1 --max-steps 1 \
    --save-every 0 --device "$device" --dtype "$dtype" --recompute "${vtmod[@]}" 2> "$work/p4-sft.err"
  local rc=$?
  [ -n "${poll:-}" ] && kill "$poll"
  [ $rc = 0 ] || { tail -3 "$work/p4-sft.err" >&2; return 1; }
  python3 - "$work/sft/log.jsonl" "$gpu" "sft, $what, recompute, $dtype" <<'PY' || return 1
import json, sys
s = [json.loads(l) for l in open(sys.argv[1])][-1]
gpu = max((int(l) for l in open(sys.argv[2]) if l.strip().isdigit()), default=None)
mem = f"peak GPU memory {gpu} MiB" if gpu else f"peak RSS {s.get('peak_rss_bytes', 0) / 2**20:.0f} MiB"
print(f"| 4. train {sys.argv[3]} | {s['seconds']:.2f} s per sample ({s['tokens']} answer tokens); {mem} | measured |")
PY
  gpu="$work/gpu-grpo.txt"
  : > "$gpu"
  [ "$device" = cuda ] && { poll_gpu "$gpu" & poll=$!; }
  "$vti" --workdir "$recwork" train grpo "$data" --model "$model" --out "$work/grpo" --batch 1 --group 8 --max-steps 1 \
    --lora-rank 64 --meteor 0 --device "$device" --dtype "$dtype" 2> "$work/p4-grpo.err"
  rc=$?
  [ "$device" = cuda ] && kill "$poll"
  [ $rc = 0 ] || { tail -3 "$work/p4-grpo.err" >&2; return 1; }
  python3 - "$work/grpo/log.jsonl" "$gpu" "grpo, $what, G = 8, LoRA 64, $dtype" <<'PY'
import json, sys
s = [json.loads(l) for l in open(sys.argv[1])][-1]
gpu = max((int(l) for l in open(sys.argv[2]) if l.strip().isdigit()), default=None)
mem = f"peak GPU memory {gpu} MiB" if gpu else f"peak RSS {s.get('peak_rss_bytes', 0) / 2**20:.0f} MiB"
print(f"| 4. train {sys.argv[3]} | {s['seconds']:.2f} s per prompt ({s['rollout_s']:.2f} s of rollouts, "
      f"{s['completion_tokens']:.0f} tokens a completion); {mem} | measured |")
PY
}

# Part 5: the server under 1 and 8 concurrent clients.
part5() {
  local seconds=12
  $quick && seconds=4
  python3 "$here/scripts/bench/bench_serve.py" --vti "$vti" --device "$device" --clients 1,8 --max-batch 8 \
    --seconds "$seconds" --max-tokens 16 > "$work/p5.out" 2> "$work/p5.err" || { tail -3 "$work/p5.err" >&2; return 1; }
  grep -E '^\| [0-9]+ \|' "$work/p5.out" | while IFS='|' read -r _ clients batch done rps p50 p99 failed errors abuse up _; do
    local verdict=measured
    [ "$(echo $failed)" = 0 ] && [ "$(echo $errors)" = 0 ] && [ "$(echo $up)" = yes ] || verdict=FAIL
    row "5. serve, $device, $(echo $clients) clients, --max-batch $(echo $batch)" \
      "$(echo $rps) requests/s ($(echo $done) answered, p50 $(echo $p50) s, p99 $(echo $p99) s; $(echo $failed) failed, $(echo $errors) server errors)" "$verdict"
  done
}

if [ -n "$part" ]; then
  # One part, in a process group of its own (see below).
  vti="$work/vti"
  cd "$work"
  "part$part"
  exit $?
fi

# Where the CUDA libraries come from. On a GPU machine: the driver's libcuda and PyTorch's CUDA
# 13 libraries, never the stubs. On a CPU-only machine (--device cpu): the stubs, which let the
# binary start and answer "no device" if CUDA were asked for.
libraries() {
  local dirs=() site
  if [ "$device" = cuda ]; then
    site="$("$python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])' 2>/dev/null || true)"
    for d in "$site"/nvidia/*/lib "$site"/torch/lib /usr/local/cuda/lib64 /usr/local/cuda/targets/x86_64-linux/lib; do
      [ -d "$d" ] && dirs+=("$d")
    done
  fi
  LD_LIBRARY_PATH="$(IFS=:; echo "${dirs[*]}")${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
  export LD_LIBRARY_PATH
  # ldd's answer is kept and searched, not piped into `grep -q`: with pipefail, grep's early exit
  # can fail the pipe (ldd's SIGPIPE) and so the test.
  local found
  found="$(ldd "$vti")"
  if [ "$device" = cpu ] && grep -q "not found" <<< "$found"; then
    export LD_LIBRARY_PATH="$here/stubs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    found="$(ldd "$vti")"
  fi
  # PyTorch's CUDA 13 wheels have no cuRAND: the bundle's stand-in, only where none is found.
  if grep -q "libcurand.so.10 => not found" <<< "$found"; then
    export LD_LIBRARY_PATH="$LD_LIBRARY_PATH:$here/curand"
    curand="the bundle's stand-in (curand/; no libcurand.so.10 on this machine)"
    found="$(ldd "$vti")"
  fi
  local missing
  missing="$(grep "not found" <<< "$found" | awk '{print $1}' | tr '\n' ' ')"
  if [ -n "$missing" ]; then
    echo "check: the CUDA 13 libraries vti links are not on this machine: $missing(the driver gives libcuda.so.1; PyTorch built for CUDA 13 gives the others; --python names that Python)" >&2
    return 1
  fi
  if [ "$device" = cuda ] && grep -q "$here/stubs" <<< "$found"; then
    echo "check: vti would load a stub instead of the GPU's own libraries" >&2
    return 1
  fi
  # Which libraries it will run on, for the table's header.
  libs="$(awk '/libcuda\.so|libcublas\.so|libcudart\.so|libcurand\.so/ {print $1 " " $3}' <<< "$found" | tr '\n' ';' | sed 's/;$//; s/;/; /g')"
}

curand=""
work="$(mktemp -d "${TMPDIR:-/tmp}/vti-check.XXXXXX")"
trap 'rm -rf "$work"' EXIT
vti="$work/vti"
python3 -c 'import gzip, shutil, sys; shutil.copyfileobj(gzip.open(sys.argv[1]), open(sys.argv[2], "wb"))' \
  "$here/vti.gz" "$vti" && chmod +x "$vti" || { echo "check: cannot unpack $here/vti.gz" >&2; exit 1; }
libraries || exit 1
started=$SECONDS
{
  echo "# vti device check"
  echo
  echo "$(sed -n 1p "$here/BUILD"); $(date -u +%Y-%m-%d) on $(if [ "$device" = cuda ]; then gpu_name; else echo "the CPU ($threads threads)"; fi)$($quick && echo ", --quick")"
  echo
  echo "CUDA libraries: $libs${curand:+ (cuRAND: $curand)}"
  echo
  echo "| part | result | verdict |"
  echo "|---|---|---|"
} > "$work/table.md"
cat "$work/table.md"
failed=0
for n in 1 2 3 4 5; do
  limit="$(limit_of "$n")"
  # Each part in its own session, so that a timeout ends all it started (servers included).
  setsid bash "$0" --device "$device" --python "$python" $($quick && echo --quick) --part "$n" "$work" \
    > "$work/part$n.rows" 2> "$work/part$n.err" &
  pid=$!
  waited=0
  while kill -0 "$pid" 2>/dev/null && [ "$waited" -lt "$limit" ]; do
    sleep 1
    waited=$((waited + 1))
  done
  if kill -0 "$pid" 2>/dev/null; then
    kill -TERM -- "-$pid" 2>/dev/null
    sleep 2
    kill -KILL -- "-$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
    row "$n." "not run: stopped at its limit of $limit s" "not run" >> "$work/part$n.rows"
    failed=1
  elif ! wait "$pid"; then
    row "$n." "failed: $(tail -1 "$work/part$n.err" | tr '|' '/')" "FAIL" >> "$work/part$n.rows"
    failed=1
  fi
  grep -q "| FAIL |" "$work/part$n.rows" && failed=1
  cat "$work/part$n.rows" | tee -a "$work/table.md"
done
echo | tee -a "$work/table.md"
echo "$((SECONDS - started)) s in all" | tee -a "$work/table.md"
mkdir -p "$(dirname "$out")"
cp "$work/table.md" "$out.tmp" && mv "$out.tmp" "$out"
exit "$failed"
