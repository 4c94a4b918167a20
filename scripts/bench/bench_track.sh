#!/usr/bin/env bash
# Speed and accuracy of `vti track` on a synthetic 640x480, 30 fps tour with exact ground truth.
#
# Usage: scripts/bench/bench_track.sh [SEED] [ROOMS]
#
# Renders the tour (once, into target/bench-track/), then tracks it at the default sampling
# (10 fps, frames at most 640 px) without depth and with the true depth, and prints for each:
# the real-time factor (video seconds per second of wall time, decode + pose + actions), peak
# memory, and how the recovered actions compare with the true ones. Leaves every frame's pose in
# target/bench-track/{mono,depth}.poses.jsonl for scripts/bench/bench_colmap.sh.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/setup/env.sh
py=.deps/venv/bin/python
cargo build --release --locked --quiet
vti="$PWD/target/release/vti"
seed="${1:-1}"
rooms="${2:-4}"
dir="target/bench-track"
mkdir -p "$dir"
video="$dir/tour-$seed-$rooms.mp4"
if [ ! -e "$video.gt.json" ]; then
  echo "bench: rendering $video" >&2
  "$vti" synth --seed "$seed" --rooms "$rooms" --size 640x480 --fps 30 --depth "$video" > "$video.truth.jsonl"
fi
duration=$("$py" scripts/bench/records.py duration "$video.gt.json")
for mode in mono depth; do
  extra=()
  [ "$mode" = depth ] && extra=(--depth-dir auto)
  /usr/bin/time -f "%e %M" -o "$dir/time.txt" "$vti" track "${extra[@]}" \
    --poses "$dir/$mode.poses.jsonl" "$video" > "$dir/$mode.jsonl"
  cp "$dir/time.txt" "$dir/$mode.time.txt"
  read -r wall rss < "$dir/time.txt"
  "$py" scripts/bench/records.py track-report "$video.truth.jsonl" "$dir/$mode.jsonl" "$mode" "$duration" "$wall" "$rss"
done
