#!/usr/bin/env bash
# vti batch at scale: N synthetic tours (several sizes, lengths and codecs, two of them broken),
# run once uninterrupted, then in three shards into another folder with the first shard killed
# halfway and run again; the two results must be equal (timings aside). Prints throughput.
#
# Usage: scripts/bench/bench_batch.sh [N] [JOBS]      (default 52 videos, 2 jobs)
set -euo pipefail
cd "$(dirname "$0")/../.."
n="${1:-52}"
jobs="${2:-2}"
vti="$PWD/target/release/vti"
dir="$PWD/target/bench-batch"
rm -rf "$dir" && mkdir -p "$dir/tours/sub"
sizes=(320x240 256x192 192x256 400x300 160x120)
moves=("1,1,1,2,2,2,1,1,1" "1,1,3,3,3,1,1,1" "1,1,1,1,1,1" "2,2,1,1,1,3,3,1,1" "1,3,1,1,2,1,1")
start=$(date +%s.%N)
for ((k = 0; k < n - 2; k++)); do
  name="t$k.mp4"; ((k % 4 == 0)) && name="sub/t$k.mp4"
  "$vti" synth --size "${sizes[k % 5]}" --fps 10 --seed "$k" --actions "${moves[k % 5]}" \
    "$dir/tours/$name" > /dev/null 2>&1
done
# Other codecs and containers for some.
for k in 1 6 11; do ffmpeg -v error -y -i "$dir/tours/t$k.mp4" -c:v libvpx-vp9 "$dir/tours/t$k.webm" && rm "$dir/tours/t$k.mp4"; done
for k in 2 7; do ffmpeg -v error -y -i "$dir/tours/t$k.mp4" -c:v mjpeg "$dir/tours/t$k.avi" && rm "$dir/tours/t$k.mp4"; done
for k in 3 13; do ffmpeg -v error -y -i "$dir/tours/t$k.mp4" -c:v libx264 -pix_fmt yuv420p "$dir/tours/t$k.mkv" && rm "$dir/tours/t$k.mp4"; done
echo "not a video" > "$dir/tours/broken.mp4"
head -c 3000 "$dir/tours/t5.mp4" > "$dir/tours/truncated.mp4"
made=$(echo "$(date +%s.%N) - $start" | bc)
echo "bench_batch: $n videos made in ${made} s" >&2

cd "$dir"
start=$(date +%s.%N)
"$vti" batch tours --out one --jobs "$jobs" || true
one=$(echo "$(date +%s.%N) - $start" | bc)

start=$(date +%s.%N)
"$vti" batch tours --out sharded --shard 1/3 --jobs "$jobs" 2> /dev/null &
pid=$!
while [ "$(ls sharded/items 2>/dev/null | wc -l)" -lt 4 ]; do sleep 0.1; done
kill "$pid"; wait "$pid" 2> /dev/null || true
echo "bench_batch: shard 1/3 killed after $(ls sharded/items | wc -l) stored videos" >&2
for s in 1/3 2/3 3/3; do "$vti" batch tours --out sharded --shard "$s" --jobs "$jobs" || true; done
sharded=$(echo "$(date +%s.%N) - $start" | bc)

strip() { python3 -c '
import json, sys
for l in open(sys.argv[1]):
    r = json.loads(l); r["batch"].pop("seconds"); print(json.dumps(r, sort_keys=True))' "$1"; }
if cmp -s <(strip one/results.jsonl) <(strip sharded/results.jsonl) && cmp -s one/failures.jsonl sharded/failures.jsonl; then
  same="yes"
else
  same="NO"
fi
python3 - "$n" "$one" "$sharded" "$same" "$jobs" <<'PY'
import json, sys
n, one, sharded, same, jobs = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3]), sys.argv[4], sys.argv[5]
s = json.load(open("one/summary.json"))
print(f"| videos | done | failed | jobs | uninterrupted | 3 shards + kill + resume | videos/min | s per video (CPU) | same results |")
print(f"|---|---|---|---|---|---|---|---|---|")
print(f"| {n} | {s['done']} | {s['failed']} | {jobs} | {one:.1f} s | {sharded:.1f} s | {60 * n / one:.1f} | {s['seconds_per_video']:.2f} | {same} |")
f = s["faithfulness"]
print(f"faithfulness of the built-in speaker to the tracked routes: {f['score']:.4f} (exact {f['exact']:.4f})")
print("stage seconds, summed:", {k: round(v, 1) for k, v in s["seconds"].items()})
PY
[ "$same" = yes ]
