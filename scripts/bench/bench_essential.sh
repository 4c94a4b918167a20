#!/usr/bin/env bash
# The essential matrix's RANSAC, vti's own against OpenCV's findEssentialMat, on the same
# synthetic pairs (examples/bench_essential.rs: varied scenes, 0-70 % outliers).
#
# Usage: scripts/bench/bench_essential.sh [CASES] [SEED]
#
# Prints one JSON line: ms a call for each (median, mean), the mean's ratio, and in how many
# cases both flag exactly the same pairs as inliers.
set -euo pipefail
cd "$(dirname "$0")/../.."
source scripts/setup/env.sh
cargo run --release --locked --quiet --example bench_essential -- "${1:-200}" "${2:-1}"
