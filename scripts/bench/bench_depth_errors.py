"""How `vti track` holds up under a depth model's errors, imitated on real images.

Usage: .deps/venv/bin/python scripts/bench/bench_depth_errors.py [--vti BIN] [--real DIR]
       [--levels 0,0.05,0.1,0.2] [--out DIR] [--seed N]

Real depth-model weights cannot be fetched here, but their errors can be made on real frames: from
the 7-Scenes depth maps (every third frame, 10 fps), each level e writes relative-disparity maps
as Depth-Anything-V2 gives them (affine-invariant inverse depth, dense, at its 518-pixel input
size): the holes filled, the depth edges blurred (a Gaussian of 1 + 10e pixels), noise of e/2 of
the disparity per pixel, and a per-frame affine error (scale exp(N(0, e)), shift N(0, e) times the
median disparity). They are saved as .npy and tracked exactly as the model's outputs would be:
`vti track --depth-dir DIR --depth-kind depth-anything-v2` (scale fitted to the floor below a
camera --eye-height up). The table gives the same scores as scripts/bench/bench_real.py.
"""

import argparse
import json
import os
import subprocess
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

from bench_real import retimed_truth

ROOT = Path(__file__).resolve().parents[2]
SEQ = "7scenes-tsdf-fusion-1000"


def disparity(depth_mm, e, rng):
    z = depth_mm.astype(np.float64) / 1000.0
    valid = (depth_mm > 0) & (depth_mm < 65535)
    d = np.where(valid, 1.0 / np.maximum(z, 1e-3), 0.0)
    # Holes take the nearest valid disparity (a model's output has none).
    if (~valid).any() and valid.any():
        idx = ndimage.distance_transform_edt(~valid, return_distances=False, return_indices=True)
        d = d[tuple(idx)]
    d = ndimage.gaussian_filter(d, 1.0 + 10.0 * e)
    d = d * (1.0 + rng.normal(0.0, e / 2.0, d.shape))
    med = float(np.median(d))
    d = np.exp(rng.normal(0.0, e)) * d + rng.normal(0.0, e) * med
    # At the model's input size (518 on the short side, whole 14-pixel patches).
    h, w = d.shape
    oh, ow = 518, int(round(518 * w / h / 14)) * 14
    img = Image.fromarray(d.astype(np.float32), mode="F").resize((ow, oh), Image.BILINEAR)
    return np.asarray(img, dtype=np.float32)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vti", default=str(ROOT / "target/release/vti"))
    ap.add_argument("--real", default=os.environ.get("VTI_REAL_DIR", str(ROOT.parent / "shared/data/real")))
    ap.add_argument("--levels", default="0,0.05,0.1,0.2")
    ap.add_argument("--out", default=str(ROOT / "target/bench-depth-errors"))
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    real, out = Path(a.real) / SEQ, Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    truth = out / "truth.csv"
    retimed_truth(real / "groundtruth.csv", 30.0, truth)
    print("| error | yaw err med/max/final (deg) | length (as tracked) | ATE sim3 (m) | frames scaled by depth |")
    print("|---|---|---|---|---|")
    for level in [float(x) for x in a.levels.split(",")]:
        rng = np.random.default_rng(a.seed)
        folder = out / f"e{level:g}"
        folder.mkdir(exist_ok=True)
        for png in sorted((real / "depth10fps").glob("frame-*.depth.png")):
            index = int(png.name[len("frame-"):-len(".depth.png")])
            np.save(folder / f"{index:06d}.npy", disparity(np.asarray(Image.open(png)), level, rng))
        poses, record = out / f"e{level:g}.poses.jsonl", out / f"e{level:g}.jsonl"
        with open(record, "w") as f:
            subprocess.run([a.vti, "track", "--intrinsics", "585,585,320,240", "--depth-dir", str(folder),
                            "--depth-kind", "depth-anything-v2", "--poses", str(poses), str(real / "video.mp4")],
                           stdout=f, check=True)
        e = json.loads(subprocess.run([a.vti, "eval", "trajectory", str(poses), str(truth), "--gt-format", "csv",
                                       "--format", "json", "--plot", str(out / f"e{level:g}.png")],
                                      capture_output=True, text=True, check=True).stdout)
        h = e["heading"]
        scale = json.loads(open(record).readline())["segment"]["scale"]
        print(f"| {100 * level:.0f} % | {h['error_deg']['median']:.1f} / {h['error_deg']['max']:.1f} / {h['final_deg']:+.1f} "
              f"| {e['estimate_length'] / e['scale'] / e['length']:.2f}x | {e['ate']['rmse']:.3f} "
              f"| {scale['depth']} of {sum(scale.values())} |")


if __name__ == "__main__":
    main()
