#!/usr/bin/env bash
# Speed of the visual trajectory prompts and of the one-shot `vti video`.
#
# Usage: scripts/bench/bench_render.sh [SEED]
#
# Keyframes a 640x480 synthetic tour with its true depth (rendered by
# scripts/bench/bench_track.sh into target/bench-track/ if it is not there yet), then times
# `vti render` on them (milliseconds per keyframe: reading the frame and depth, cues, drawing,
# writing overlay and mask); then the same for the panorama layout on simulator-style views
# (256x384 per view, 768x384 out); and `vti video` end to end on the bundled tour.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/setup/env.sh
py=.deps/venv/bin/python
cargo build --release --locked --quiet
vti="$PWD/target/release/vti"
seed="${1:-1}"
dir="target/bench-track"
video="$dir/tour-$seed-4.mp4"
[ -e "$video.gt.json" ] || bash scripts/bench/bench_track.sh "$seed" 4 > /dev/null
work="$dir/render-work"
rm -rf "$work"
"$vti" --workdir "$work" keyframes --depth-dir auto "$video" > "$dir/keyframes.jsonl"
# The smaller of two numbers (awk: bash has no floating point).
smaller() {
  awk -v a="$1" -v b="$2" 'BEGIN { print (a + 0 < b + 0) ? a : b }'
}
# Best of five runs of `vti render ARGS... RECORDS`, in milliseconds per keyframe of RECORDS.
per_keyframe() {
  local records="${*: -1}" n best="" start end t
  n=$("$py" scripts/bench/records.py keyframes "$records")
  for _ in 1 2 3 4 5; do
    start=$(date +%s.%N)
    "$vti" "$@" > /dev/null
    end=$(date +%s.%N)
    t=$(awk -v s="$start" -v e="$end" -v n="$n" 'BEGIN { printf "%.6f", (e - s) * 1000 / n }')
    best=$(smaller "$t" "${best:-1e9}")
  done
  echo "$n $best"
}
read -r n best < <(per_keyframe --workdir "$work" render "$dir/keyframes.jsonl")
printf 'render: %d keyframes of 640x480, %.1f ms per keyframe (best of 5)\n' "$n" "$best"
sim="$dir/views-$seed"
if [ ! -e "$sim/views.jsonl" ]; then
  rm -rf "$sim" && mkdir -p "$sim"
  "$vti" synth --seed "$seed" --size 256x384 --fov 90 --fps 2 --views "$sim/views" "$sim/t.mp4" \
    | "$vti" keyframes --preset reference > "$sim/views.jsonl"
fi
read -r n best < <(per_keyframe --workdir "$work" render --views "$sim/views" "$sim/views.jsonl")
printf 'render: %d panorama keyframes (3 x 256x384 views with depth), %.1f ms per keyframe (best of 5)\n' "$n" "$best"
best=""
for _ in 1 2 3; do
  /usr/bin/time -f "%e %M" -o "$dir/time.txt" "$vti" video examples/tour/tour.mp4 > /dev/null
  read -r wall rss < "$dir/time.txt"
  best=$(smaller "$wall" "${best:-1e9}")
done
dur=$("$py" scripts/bench/records.py duration examples/tour/tour.mp4.gt.json)
printf 'video: examples/tour/tour.mp4 (%.1f s, 320x240) in %.2f s end to end (best of 3), peak memory %d MiB\n' \
  "$dur" "$best" "$((rss / 1024))"
