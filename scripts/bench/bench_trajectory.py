"""`vti eval trajectory` against evo_ape + evo_rpe, as a user runs them (whole commands), on
7-Scenes' 1000 ground-truth poses (../shared/data/real, or a synthetic loop of as many without
it) and an estimate drawn from them by a similarity with noise: median wall seconds of --runs.

Usage: .deps/venv/bin/python scripts/bench/bench_trajectory.py [--vti target/release/vti] [--runs 5]
       [--poses N]   (N > 1000: a synthetic loop of N poses instead)
"""

import argparse
import math
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
REAL = os.path.join(ROOT, "../shared/data/real/7scenes-tsdf-fusion-1000/groundtruth.csv")


def truth(n):
    if n <= 1000 and os.path.isfile(REAL):
        rows = [l.strip().split(",") for l in open(REAL).readlines()[1:n + 1]]
        return [[float(x) for x in r] for r in rows], "7-Scenes ground truth"
    out = []
    for i in range(n):
        s = i * 0.002
        yaw = s * 3
        out.append([i / 30, 2 * math.cos(s), 0.05 * math.sin(5 * s), 1.5 * math.sin(2 * s),
                    0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)])
    return out, "a synthetic loop"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vti", default=os.path.join(ROOT, "target/release/vti"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--poses", type=int, default=1000)
    a = ap.parse_args()
    a.vti = os.path.abspath(a.vti)
    gt, what = truth(a.poses)
    rng = random.Random(0)
    tmp = tempfile.mkdtemp(prefix="vti-bench-traj-")
    with open(os.path.join(tmp, "gt.tum"), "w") as f:
        f.writelines(" ".join(f"{x:.9f}" for x in r) + "\n" for r in gt)
    with open(os.path.join(tmp, "est.tum"), "w") as f:
        for r in gt:
            p = [0.6 * (x + rng.gauss(0, 0.02)) + 1.0 for x in r[1:4]]
            f.write(" ".join(f"{x:.9f}" for x in [r[0] + rng.uniform(-0.003, 0.003)] + p + r[4:]) + "\n")
    bindir = os.path.dirname(sys.executable)
    sides = {
        "vti": [[a.vti, "eval", "trajectory", "--est-format", "tum", "--gt-format", "tum", "--align", "sim3",
                 "est.tum", "gt.tum"]],
        "evo": [[os.path.join(bindir, "evo_ape"), "tum", "gt.tum", "est.tum", "-as"],
                [os.path.join(bindir, "evo_rpe"), "tum", "gt.tum", "est.tum", "-as"]],
    }
    times = {k: [] for k in sides}
    for _ in range(a.runs):
        for name, cmds in sides.items():
            t0 = time.perf_counter()
            for c in cmds:
                subprocess.run(c, cwd=tmp, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            times[name].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{len(gt)} poses ({what}), Sim(3) alignment, ATE and RPE; median of {a.runs} runs\n")
    print("| tool | seconds | |\n|---|---|---|")
    import evo
    print(f"| evo_ape + evo_rpe {evo.__version__} | {med['evo']:.3f} | |")
    print(f"| vti eval trajectory | {med['vti']:.3f} | {med['evo'] / med['vti']:.0f}x faster |")


if __name__ == "__main__":
    main()
