#!/usr/bin/env bash
# Builds the GPU bundle: one folder, at most 60 MiB, with everything the device check needs on a
# GPU machine that has only a driver, Python with torch and transformers, and nvidia-smi (no Rust,
# no network). Copy it there and run `./check.sh` (scripts/gpu/check.sh says what it prints).
#
# Usage: scripts/gpu/bundle.sh [--out DIR] [--profile release|dev]
#   --out      the folder to fill (default target/gpu-bundle; replaced whole)
#   --profile  cargo's profile for the bundle's vti (default release; the test command builds
#              dev, which it has built already, and the table then says so)
#
# Needs `scripts/setup.sh --cuda`. The bundle holds:
#   vti.gz               the lean build (--no-default-features --features cuda), stripped: it
#                        links only the C runtime and CUDA's own libraries, found on the GPU
#                        machine (its driver, its PyTorch's CUDA 13 libraries)
#   stubs/               the link-time stubs of those libraries, used only by `--device cpu`
#                        on a machine that has no CUDA libraries at all (CI)
#   curand/              libcurand.so.10 for GPU machines without one (PyTorch brings none)
#   records/             synthetic tours, keyframes and masks rendered by the full vti
#   tests/fixtures/qwen3vl/  the tiny random Qwen3-VL checkpoint with VTMod
#   scripts/             the transformers side and the serving benchmark, at their paths in the
#                        repository so that they run unchanged
#   check.sh, README.md
set -euo pipefail
cd "$(dirname "$0")/../.."
out=target/gpu-bundle profile=release
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="$2"; shift 2 ;;
    --profile) profile="$2"; shift 2 ;;
    *) echo "bundle: unknown argument $1" >&2; exit 2 ;;
  esac
done
case "$profile" in
  release) dir=release ;;
  dev) dir=debug ;;
  *) echo "bundle: --profile is release or dev, not $profile" >&2; exit 2 ;;
esac
source scripts/setup/env.sh
if [ -z "${CUDA_ROOT:-}" ]; then
  echo "bundle: no CUDA toolkit in .deps/cuda: run scripts/setup.sh --cuda first" >&2
  exit 1
fi
tmp="$(mktemp -d "${TMPDIR:-/tmp}/vti-bundle.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

# The full vti (with video, and with CUDA so that it shares the test build's dependencies)
# renders the records; the lean one goes into the bundle. Each is copied out as soon as it is
# built, since both are target/$dir/vti.
echo "bundle: building vti (video, cuda; $profile)" >&2
cargo build --locked --quiet --profile "$profile" --features cuda
cp "target/$dir/vti" "$tmp/vti-full"
echo "bundle: building the lean vti (no default features, cuda; $profile)" >&2
cargo build --locked --quiet --profile "$profile" --no-default-features --features cuda
mkdir -p "$tmp/bundle"
strip -o "$tmp/vti-lean" "target/$dir/vti"
# Put the full binary back where cargo and the tests expect it (nothing is compiled again).
cargo build --locked --quiet --profile "$profile" --features cuda
# Compressed: CUDA's kernels make the binary about 70 MB, a third of that gzipped.
gzip -6 -n -c "$tmp/vti-lean" > "$tmp/bundle/vti.gz"

b="$tmp/bundle"
# Records: two synthetic tours of different sizes and routes with the simulator's views,
# keyframed and rendered with their masks, described by the built-in speaker (their instruction
# is what training fits). Paths in records are relative to the work folder, which holds the views.
mkdir -p "$b/records/work"
(
  cd "$b/records/work"
  "$tmp/vti-full" synth --seed 3 --rooms 5 --size 256x384 --hfov 90 --fps 2 --actions 1,1,1,2,2,2,1,1,0 \
    --views v a.mp4 > "$tmp/a.jsonl"
  "$tmp/vti-full" synth --seed 8 --rooms 6 --size 320x240 --hfov 100 --fps 2 --actions 1,3,3,3,1,1,1,2,1,0 \
    --views v b.mp4 > "$tmp/b.jsonl"
  cat "$tmp/a.jsonl" "$tmp/b.jsonl" | "$tmp/vti-full" --workdir . keyframes \
    | "$tmp/vti-full" --workdir . render --views v \
    | "$tmp/vti-full" --workdir . describe --speaker builtin --format jsonl \
    | sed "s#\"$PWD/#\"#g" > ../tours.jsonl
) 2> "$tmp/records.err" || { cat "$tmp/records.err" >&2; exit 1; }
if grep -q "\"/" "$b/records/tours.jsonl"; then
  echo "bundle: the records still name absolute paths" >&2
  exit 1
fi
[ "$(wc -l < "$b/records/tours.jsonl")" = 2 ] || { echo "bundle: the records were not made" >&2; exit 1; }

mkdir -p "$b/tests/fixtures/qwen3vl" "$b/scripts/bench" "$b/scripts/fixtures" "$b/stubs"
cp -r tests/fixtures/qwen3vl/model tests/fixtures/qwen3vl/vtmod "$b/tests/fixtures/qwen3vl/"
cp scripts/bench/bench_vlm_hf.py scripts/bench/bench_serve.py "$b/scripts/bench/"
cp scripts/fixtures/make_qwen3vl_matrix.py scripts/fixtures/make_qwen3vl_fixtures.py "$b/scripts/fixtures/"
cp -P "$CUDA_ROOT"/lib/stubs/*.so* "$b/stubs/"
cp "$CUDA_ROOT/lib/libcudart.so.13" "$b/stubs/"
# cuRAND for GPU machines without it (scripts/gpu/curand_standin.c says why four functions do).
wanted="$(nm -D --undefined-only "$tmp/vti-lean" | awk '$2 ~ /^curand/ {print $2}' | sort | tr '\n' ' ')"
if [ "$wanted" != "curandCreateGenerator curandDestroyGenerator curandSetPseudoRandomGeneratorSeed curandSetStream " ]; then
  echo "bundle: vti now calls cuRAND for $wanted: scripts/gpu/curand_standin.c must provide them" >&2
  exit 1
fi
mkdir -p "$b/curand"
gcc -shared -fPIC -O2 -Wall -Werror -Wl,-soname,libcurand.so.10 -o "$b/curand/libcurand.so.10" scripts/gpu/curand_standin.c
cp scripts/gpu/check.sh scripts/gpu/README.md "$b/"
cat > "$b/BUILD" <<INFO
vti $(git describe --always --dirty 2>/dev/null || echo unknown), profile $profile, features: cuda (no video)
built $(date -u +%Y-%m-%dT%H:%M:%SZ) with CUDA $(nvcc --version | sed -n 's/.*release \([0-9.]*\).*/\1/p'), CUDA_COMPUTE_CAP=$CUDA_COMPUTE_CAP
INFO
size=$(du -sm "$b" | cut -f1)
if [ "$size" -gt 60 ]; then
  echo "bundle: $size MiB, over the 60 MiB a device check may carry" >&2
  du -sm "$b"/* >&2
  exit 1
fi
rm -rf "$out"
mkdir -p "$(dirname "$out")"
mv "$b" "$out"
echo "bundle: $out ($size MiB)" >&2
