"""Compares estimated camera trajectories with a synthetic tour's ground truth.

Usage: .deps/venv/bin/python scripts/bench/compare_trajectories.py VIDEO.gt.json NAME=FILE@SECONDS...

FILE is either `vti track --poses` output (JSON lines with t and a Habitat pose) or a COLMAP
text model's images.txt (frames named by their index at 10 fps). SECONDS is the wall time the
method took. Each trajectory is aligned to the truth by the similarity (rotation, translation,
scale) that fits its camera centres best (Umeyama), since COLMAP has no metric scale; the table
gives the remaining position error (RMS, metres), the heading error on the floor plane (RMS,
degrees), and the scale the alignment needed, metres per unit of the method's output (1.0 for a
method whose distances are metric; COLMAP's units are arbitrary).
"""

import json
import math
import sys

import numpy as np


def quat_to_matrix(x, y, z, w):
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def habitat(pose):
    """Camera centre and viewing direction of a Habitat pose (camera looks along -z)."""
    r = quat_to_matrix(*pose["q"])
    return np.array(pose["t"]), r @ np.array([0.0, 0.0, -1.0])


def read_truth(path):
    frames = json.load(open(path))["frames"]
    return [(f["t"], *habitat(f["pose"])) for f in frames]


def read_vti(path):
    out = []
    for line in open(path):
        r = json.loads(line)
        out.append((r["t"], *habitat(r["pose"])))
    return out


def read_colmap(path, fps=10.0):
    lines = [l for l in open(path) if not l.startswith("#")]
    out = []
    # Two lines per image: the pose, then its 2-D points.
    for line in lines[0::2]:
        f = line.split()
        if len(f) < 10:
            continue
        qw, qx, qy, qz, tx, ty, tz = map(float, f[1:8])
        r = quat_to_matrix(qx, qy, qz, qw)  # world to camera
        centre = -r.T @ np.array([tx, ty, tz])
        forward = r.T @ np.array([0.0, 0.0, 1.0])
        out.append((int(f[9].split(".")[0]) / fps, centre, forward))
    return sorted(out, key=lambda e: e[0])


def umeyama(src, dst):
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    u, d, vt = np.linalg.svd(cov)
    s = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        s[2, 2] = -1
    r = u @ s @ vt
    var = (xs ** 2).sum() / len(src)
    c = np.trace(np.diag(d) @ s) / var if var > 0 else 1.0
    return r, c, mu_d - c * r @ mu_s


def yaw(forward):
    return math.atan2(-forward[0], -forward[2])


def compare(truth, est):
    times = np.array([t for t, _, _ in truth])
    pairs = []
    for t, c, f in est:
        k = int(np.abs(times - t).argmin())
        pairs.append((truth[k], (c, f)))
    src = np.array([e[0] for _, e in pairs])
    dst = np.array([g[1] for g, _ in pairs])
    r, c, t = umeyama(src, dst)
    aligned = (c * (r @ src.T)).T + t
    ate = math.sqrt(((aligned - dst) ** 2).sum(1).mean())
    errs = []
    for g, e in pairs:
        d = yaw(r @ e[1]) - yaw(g[2])
        errs.append(math.degrees(math.atan2(math.sin(d), math.cos(d))))
    heading = math.sqrt(np.mean(np.square(errs)))
    return ate, heading, c


def main():
    truth = read_truth(sys.argv[1])
    duration = truth[-1][0]
    length = sum(np.linalg.norm(truth[i + 1][1] - truth[i][1]) for i in range(len(truth) - 1))
    sampled = int(duration * 10) + 1
    print(f"tour: {duration:.1f} s, {length:.1f} m walked, {sampled} frames at 10 fps")
    print(f"{'method':10} {'wall s':>7} {'x real time':>11} {'posed':>9} {'ATE m':>6} "
          f"{'heading deg':>11} {'m per unit':>10}")
    for arg in sys.argv[2:]:
        name, rest = arg.split("=", 1)
        path, wall = rest.rsplit("@", 1)
        est = read_colmap(path) if path.endswith(".txt") else read_vti(path)
        ate, heading, scale = compare(truth, est)
        wall = float(wall)
        print(f"{name:10} {wall:7.1f} {duration / wall:11.2f} {len(est):4d}/{sampled:<4d} "
              f"{ate:6.2f} {heading:11.1f} {scale:10.2f}")


if __name__ == "__main__":
    main()
