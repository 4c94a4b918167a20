#!/usr/bin/env bash
# vti's tracking side by side with COLMAP (the structure-from-motion tool that real room-tour
# pipelines use) on the same synthetic 640x480, 30 fps tour with exact ground truth.
#
# Usage: scripts/bench/bench_colmap.sh [SEED] [ROOMS]      (needs the Debian package `colmap`)
#
# Runs scripts/bench/bench_track.sh (vti without and with depth), then COLMAP on the frames vti
# sees (10 fps, extracted with ffmpeg; known intrinsics; SIFT on the CPU, sequential matching,
# incremental mapping), and prints for each: wall time, frames with a pose, the trajectory error
# after a best similarity alignment to the truth, the heading error, and the scale it found.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/setup/env.sh
py=.deps/venv/bin/python
if ! command -v colmap >/dev/null; then
  echo "bench_colmap: COLMAP is not installed (apt-get install colmap)" >&2
  exit 1
fi
seed="${1:-1}"
rooms="${2:-4}"
bash scripts/bench/bench_track.sh "$seed" "$rooms"
dir="target/bench-track"
video="$dir/tour-$seed-$rooms.mp4"
work="$dir/colmap-$seed-$rooms"
rm -rf "$work" && mkdir -p "$work/frames" "$work/sparse" "$work/txt"
camera=$("$py" scripts/bench/records.py camera "$video.gt.json")
export QT_QPA_PLATFORM=offscreen
start=$(date +%s.%N)
ffmpeg -v error -i "$video" -vf fps=10 -start_number 0 "$work/frames/%06d.png"
colmap feature_extractor --database_path "$work/db.db" --image_path "$work/frames" \
  --ImageReader.single_camera 1 --ImageReader.camera_model PINHOLE \
  --ImageReader.camera_params "$camera" --SiftExtraction.use_gpu 0 > "$work/log.txt" 2>&1
colmap sequential_matcher --database_path "$work/db.db" --SiftMatching.use_gpu 0 >> "$work/log.txt" 2>&1
colmap mapper --database_path "$work/db.db" --image_path "$work/frames" --output_path "$work/sparse" \
  --Mapper.ba_refine_focal_length 0 --Mapper.ba_refine_principal_point 0 \
  --Mapper.ba_refine_extra_params 0 >> "$work/log.txt" 2>&1
end=$(date +%s.%N)
# The largest model COLMAP made (it may break the video into several).
best=$(for m in "$work"/sparse/*/; do echo "$(stat -c %s "$m/images.bin") $m"; done | sort -n | tail -1 | cut -d' ' -f2)
colmap model_converter --input_path "$best" --output_path "$work/txt" --output_type TXT >> "$work/log.txt" 2>&1
"$py" scripts/bench/compare_trajectories.py "$video.gt.json" \
  "vti mono=$dir/mono.poses.jsonl@$(cut -d' ' -f1 "$dir/mono.time.txt")" \
  "vti depth=$dir/depth.poses.jsonl@$(cut -d' ' -f1 "$dir/depth.time.txt")" \
  "colmap=$work/txt/images.txt@$(awk -v s="$start" -v e="$end" 'BEGIN { printf "%.6f", e - s }')"
