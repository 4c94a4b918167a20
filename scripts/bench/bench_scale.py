"""Metric scale of `vti track` on synthetic tours: forward error by walking speed, eye height,
field of view and frame size, with and without depth.

For each setting it renders planned tours with `vti synth` (the seeds given) and tracks them
with `vti track` told the true eye height and field of view (they are the priors a user states),
once with the tours' true depth (--depth-dir auto) and once without. The forward error is the
tracked forward steps against the true ones: (tracked - true) / true, summed over the seeds'
tours. It also reports which cue scaled the frames (extra.segment.scale): the share of the
frames that moved (not a rotation, still or kept) that the floor scaled, and the share the
walking-speed prior did.

Usage: python3 scripts/bench/bench_scale.py [--vti PATH] [--seeds 1,2] [--quick] [--json FILE]
       [--grid SPEED:EYE:FOV:SIZE,...] [--no-depth] [--jobs N]
Prints a Markdown table on stdout. --grid replaces the standard settings with the ones given
(to try settings and seeds the standard table does not hold); --no-depth skips the runs with
the true depth (quicker, while working on the monocular scale).
"""

import argparse
import itertools
import json
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor


def run(cmd, cwd):
    p = subprocess.run(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, check=False)
    if p.returncode != 0:
        sys.exit(f"bench: {' '.join(cmd)} failed: {p.stderr.decode().strip()}")
    return p.stdout.decode()


def forwards(record):
    return sum(1 for s in record.get("steps", []) if s.get("action") == 1)


def has_cuts(vti):
    # A vti from before shot cuts (to benchmark it too) has no --cuts and no extra.segment.
    return "--cuts" in run([vti, "track", "--help"], ".")


def one(vti, work, speed, eye, fov, size, seed, rooms, cuts, depths):
    name = f"t_{speed}_{eye}_{fov}_{size}_{seed}.mp4"
    truth = json.loads(
        run(
            [vti, "synth", "--seed", str(seed), "--rooms", str(rooms), "--size", size,
             "--fps", "10", "--hfov", str(fov), "--eye-height", str(eye),
             "--walking-speed", str(speed), "--depth", name],
            work,
        )
    )
    out = {}
    for depth in depths:
        args = [vti, "track", "--hfov", str(fov), "--eye-height", str(eye)]
        args += ["--cuts", "ignore"] if cuts else []
        if depth:
            args += ["--depth-dir", "auto"]
        rec = json.loads(run(args + [name], work).splitlines()[0])
        scale = rec.get("segment", {}).get("scale", {})
        out[depth] = (forwards(rec), scale)
    return forwards(truth), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vti", default="target/release/vti")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--rooms", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="speeds only, at 1.25 m and 90 degrees")
    ap.add_argument("--json", help="also write the rows here")
    ap.add_argument("--grid", help="settings SPEED:EYE:FOV:SIZE, comma-separated, instead of the standard ones")
    ap.add_argument("--no-depth", action="store_true", help="skip the runs with the true depth")
    ap.add_argument("--jobs", type=int, default=1, help="tours rendered and tracked at once")
    a = ap.parse_args()
    vti = os.path.abspath(a.vti)
    seeds = [int(s) for s in a.seeds.split(",")]
    cuts = has_cuts(vti)
    if a.quick:
        grid = [(s, 1.25, 90, "320x240") for s in (0.5, 1.0, 1.4)]
    else:
        grid = [(s, e, f, "320x240") for s, e, f in itertools.product((0.5, 1.0, 1.4), (1.25, 1.6), (60, 90))]
        grid += [(1.0, 1.25, 90, "640x480"), (1.0, 1.6, 60, "480x270")]
    if a.grid:
        grid = []
        for g in a.grid.split(","):
            sp, ey, fo, sz = g.split(":")
            grid.append((float(sp), float(ey), int(fo), sz))
    depths = (False,) if a.no_depth else (True, False)
    rows = []
    print("| speed m/s | eye m | hfov | size | true fwd | fwd error, depth | fwd error, no depth | floor / prior share (no depth) |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as work, ThreadPoolExecutor(max(a.jobs, 1)) as pool:
        # Every tour is started at once (as many running as --jobs), the rows printed in order.
        runs = {
            (g, seed): pool.submit(one, vti, work, *g, seed, a.rooms, cuts, depths)
            for g in grid
            for seed in seeds
        }
        for speed, eye, fov, size in grid:
            true_total, got = 0, {d: 0 for d in depths}
            cues = {"floor": 0, "prior": 0, "depth": 0}
            for seed in seeds:
                t, out = runs[((speed, eye, fov, size), seed)].result()
                true_total += t
                for d in depths:
                    got[d] += out[d][0]
                for k in cues:
                    cues[k] += out[False][1].get(k, 0)
            err = {d: (got[d] - true_total) / max(true_total, 1) for d in got}
            moved = max(sum(cues.values()), 1)
            row = {
                "speed": speed, "eye": eye, "hfov": fov, "size": size, "true_forward": true_total,
                "error_depth": err.get(True), "error_no_depth": err[False],
                "floor_share": cues["floor"] / moved, "prior_share": cues["prior"] / moved,
            }
            rows.append(row)
            print(
                f"| {speed} | {eye} | {fov} | {size} | {true_total} | "
                f"{format(err[True], '+.1%') if True in err else '-'} | "
                f"{err[False]:+.1%} | {row['floor_share']:.0%} / {row['prior_share']:.0%} |",
                flush=True,
            )
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
