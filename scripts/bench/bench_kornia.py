"""kornia-rs against the OpenCV calls `vti track` makes, on the shared real sequences.

Usage: .deps/venv/bin/python scripts/bench/bench_kornia.py [--real DIR] [--frames N] [--threads N]

Builds scripts/bench/kornia (its own crate: vti never compiles kornia), decodes the first N frames
of 7-Scenes and TUM fr1_rpy to grey PNGs, and runs it on each: corners (OpenCV's
goodFeaturesToTrack as vti calls it, kornia's FAST), pyramidal Lucas-Kanade forward and back
(the same 21 x 21 window, 3 levels, 30 iterations), the five-point essential matrix on the same
tracks (OpenCV's findEssentialMat + recoverPose, kornia's ransac_essential_5pt + its
decomposition, and kornia's TwoViewEstimator), and for frames one second apart ORB matching
(OpenCV's ORB + cross-checked brute force, kornia's ORB + its matcher) against vti's LK. Rotation
errors are against the ground truth; fr1's lens distortion is left in for both libraries alike.

--threads sets OpenCV's and kornia's (rayon's) thread counts (default 1: per-call time).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CRATE = ROOT / "scripts" / "bench" / "kornia"

SEQUENCES = {
    "7-Scenes": ("7scenes-tsdf-fusion-1000", "585,585,320,240"),
    "TUM fr1_rpy": ("tum-fr1-rpy-gpu-odometry", "517.3,516.5,318.6,255.3"),
}

ROWS = [
    ("corners", "corners_opencv_gftt", "corners_kornia_fast"),
    ("LK forward + back", "lk_opencv", "lk_kornia"),
    ("essential, 10 fps pairs", "essential_opencv", "essential_kornia_5pt"),
    ("essential, recoverPose counting far corners", "essential_opencv_far", None),
    ("essential (kornia TwoViewEstimator)", None, "essential_kornia_twoview"),
    ("1 fps pairs: vti's LK / ORB", "wide_lk_opencv", None),
    ("1 fps pairs: ORB + essential", "wide_orb_opencv", "wide_orb_kornia"),
]


def build():
    env = dict(os.environ, CARGO_TARGET_DIR=str(ROOT / "target"))
    subprocess.run(
        ["cargo", "build", "--release", "--quiet", "--manifest-path", str(CRATE / "Cargo.toml")],
        check=True,
        env=env,
    )
    return ROOT / "target" / "release" / "bench-kornia"


def cell(stat):
    if stat is None:
        return "—"
    parts = [f"{stat['ms_median']:.2f} ms"] if stat["ms_median"] is not None else []
    if stat["err_deg_median"] is not None:  # null: no rotation in this step
        parts.append(f"{stat['err_deg_median']:.2f}° / {stat['err_deg_p90']:.2f}°")
    parts.append(f"n {stat['count_median']:.0f}")
    if stat["failed"]:
        parts.append(f"{stat['failed']} failed")
    return ", ".join(parts)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", default=str(ROOT.parent / "shared" / "data" / "real"))
    ap.add_argument("--frames", type=int, default=450)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    binary = build()
    env = dict(
        os.environ,
        OPENCV_FOR_THREADS_NUM=str(args.threads),
        RAYON_NUM_THREADS=str(args.threads),
    )
    print(f"Median time per call, rotation error against the truth (median / 90th percentile), count "
          f"(corners, tracks or inliers); {args.threads} thread(s).\n")
    for name, (folder, intrinsics) in SEQUENCES.items():
        seq = Path(args.real) / folder
        if not seq.is_dir():
            print(f"{name}: {seq} is absent, skipped", file=sys.stderr)
            continue
        with tempfile.TemporaryDirectory() as tmp:
            subprocess.run(
                ["ffmpeg", "-v", "error", "-i", str(seq / "video.mp4"), "-frames:v", str(args.frames),
                 "-vf", "format=gray", f"{tmp}/%06d.png"],
                check=True,
            )
            out = subprocess.run(
                [str(binary), tmp, str(seq / "groundtruth.csv"), intrinsics],
                check=True, capture_output=True, text=True, env=env,
            ).stdout
        r = json.loads(out)
        print(f"### {name} ({r['frames']} frames, pairs {r['step']} and {r['wide']} frames apart; {r['opencv'].split()[0]})\n")
        print("| step | OpenCV (as vti calls it) | kornia-rs 0.2 |")
        print("|---|---|---|")
        for label, a, b in ROWS:
            print(f"| {label} | {cell(r.get(a)) if a else '—'} | {cell(r.get(b)) if b else '—'} |")
        lk = r["lk_agreement_px"]
        print(f"\nLK, where both keep a track: the two end points differ by {lk['err_deg_median']:.3f} px "
              f"(median), {lk['err_deg_p90']:.3f} px (90th percentile).\n")


if __name__ == "__main__":
    main()
