#!/usr/bin/env bash
# Speed and accuracy of `vti track` on a synthetic 640x480, 30 fps tour with exact ground truth.
#
# Usage: scripts/bench_track.sh [SEED] [ROOMS]
#
# Renders the tour (once, into target/bench-track/), then tracks it at the default sampling
# (10 fps, frames at most 640 px) without depth and with the true depth, and prints for each:
# the real-time factor (video seconds per second of wall time, decode + pose + actions), peak
# memory, and how the recovered actions compare with the true ones. Leaves every frame's pose in
# target/bench-track/{mono,depth}.poses.jsonl for scripts/bench_colmap.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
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
duration=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['frames'][-1]['t'])" "$video.gt.json")
for mode in mono depth; do
  extra=()
  [ "$mode" = depth ] && extra=(--depth-dir auto)
  /usr/bin/time -f "%e %M" -o "$dir/time.txt" "$vti" track "${extra[@]}" \
    --poses "$dir/$mode.poses.jsonl" "$video" > "$dir/$mode.jsonl"
  cp "$dir/time.txt" "$dir/$mode.time.txt"
  read -r wall rss < "$dir/time.txt"
  python3 - "$video.truth.jsonl" "$dir/$mode.jsonl" "$mode" "$duration" "$wall" "$rss" <<'PY'
import json, sys
truth, got, mode, duration, wall, rss = sys.argv[1:]
acts = lambda p: [s["action"] for s in json.loads(open(p).readline())["steps"]]
def events(a):
    ev, turn = [], 0
    for x in a:
        if x in (2, 3):
            turn += 30 if x == 2 else -30
        elif turn:
            ev.append(turn)
            turn = 0
    return ev
t, g = acts(truth), acts(got)
print(f"{mode:5}: {float(duration):.1f} s of video in {float(wall):.2f} s = {float(duration)/float(wall):.1f}x real time, "
      f"peak memory {int(rss)/1024:.0f} MiB; forward {g.count(1)*0.25:.2f} m of {t.count(1)*0.25:.2f} m "
      f"({100*(g.count(1)/t.count(1)-1):+.0f}%), turns {events(g)} vs true {events(t)}")
PY
done
