#!/usr/bin/env bash
# `vti track` on synthetic tours with a channel's logo and a line of subtitles drawn over them, as
# room tours on video sites have, against the same tours without.
#
# Usage: scripts/bench/bench_overlay.sh [SEED ...]   (default: 1 3 7)
#
# Renders each 640x480, 30 fps, 4-room tour once (as scripts/bench/bench_track.sh does, into
# target/bench-track/), draws a dark box with "HOME TOUR" top right and a white outlined subtitle
# at the bottom with FFmpeg's drawtext (DejaVu Serif Bold, from Debian's fonts-dejavu-core), tracks
# both videos from the video alone, and prints for each the forward distance and turns against
# the truth and the heading error over the frames (mean / median / max / final, degrees).
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/setup/env.sh
py=.deps/venv/bin/python
cargo build --release --locked --quiet
vti="$PWD/target/release/vti"
font=/usr/share/fonts/truetype/dejavu/DejaVuSerif-Bold.ttf
[ -e "$font" ] || { echo "bench: no $font (apt install fonts-dejavu-core)" >&2; exit 1; }
dir="target/bench-track"
mkdir -p "$dir"
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(1 3 7)
for s in "${seeds[@]}"; do
  video="$dir/tour-$s-4.mp4"
  if [ ! -e "$video.gt.json" ]; then
    echo "bench: rendering $video" >&2
    "$vti" synth --seed "$s" --rooms 4 --size 640x480 --fps 30 --depth "$video" > "$video.truth.jsonl"
  fi
  over="$dir/tour-$s-4.overlay.mp4"
  if [ ! -e "$over" ]; then
    ffmpeg -v error -y -i "$video" -vf "drawbox=x=500:y=20:w=120:h=50:color=black@0.6:t=fill,\
drawtext=fontfile=$font:text='HOME TOUR':x=508:y=32:fontsize=18:fontcolor=white,\
drawtext=fontfile=$font:text='Welcome to our lovely two bedroom flat':x=60:y=430:fontsize=22:\
fontcolor=white:borderw=2:bordercolor=black" -c:v libx264 -crf 18 -pix_fmt yuv420p "$over"
  fi
  duration=$("$py" scripts/bench/records.py duration "$video.gt.json")
  for v in "$video" "$over"; do
    "$vti" track --poses "$dir/overlay.poses.jsonl" "$v" > "$dir/overlay.jsonl"
    report=$("$py" scripts/bench/records.py track-report "$video.truth.jsonl" "$dir/overlay.jsonl" mono "$duration" 1 1 | tail -1 | sed 's/.*MiB; //')
    heading=$("$py" scripts/bench/records.py heading-error "$video.gt.json" "$dir/overlay.poses.jsonl")
    echo "seed $s $(basename "$v"): $report; heading error $heading"
  done
done
