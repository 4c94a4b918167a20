"""EDTC on R2R-CE: keyframes per trajectory and pipeline throughput.

For each split with a ground-truth file, imports one record per trajectory (the evaluation
protocol), with the native 15° turns and re-quantised to the paper's 30°, and reports the mean
number of keyframes per trajectory under each EDTC preset. Then times the whole pipe
`dataset import | keyframes | describe` (one record per episode) and each stage alone, as the
median of several runs, in episodes per second.

Usage: .deps/venv/bin/python scripts/bench/bench_edtc.py [DATA_DIR] [--runs N] [--vti PATH]
DATA_DIR holds {split}.json.gz and {split}_gt.json.gz; default ../shared/data/r2r-ce.
Builds the release binary first unless --vti is given.
"""

import argparse
import gzip
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

SPLITS = ["val_seen", "val_unseen"]
PRESETS = ["paper", "reference"]


def run(cmd, stdin=None):
    p = subprocess.run(cmd, input=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, check=False)
    if p.returncode != 0:
        sys.exit(f"bench: {' '.join(cmd)} failed: {p.stderr.decode().strip()}")
    return p.stdout


def records(blob):
    return [json.loads(line) for line in blob.decode().splitlines() if line.strip()]


def timed(fn, runs):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    root = os.path.dirname(os.path.dirname(here))
    ap.add_argument("data", nargs="?", default=os.path.join(root, "..", "shared", "data", "r2r-ce"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--vti")
    args = ap.parse_args()
    if not os.path.isdir(args.data):
        sys.exit(f"bench: data directory {args.data} not found (pass the directory holding val_unseen.json.gz)")
    vti = args.vti
    if vti is None:
        subprocess.run(["cargo", "build", "--release", "--quiet", "--locked"], cwd=root, check=True)
        vti = os.path.join(root, "target", "release", "vti")

    print("## Mean keyframes per trajectory (one record per trajectory, ground-truth actions)\n")
    print("| split | trajectories | turn step | preset | mean keyframes | max | capped at 32 | mean events before cap |")
    print("|---|---|---|---|---|---|---|---|")
    throughput = []
    for split in SPLITS:
        eps = os.path.join(args.data, f"{split}.json.gz")
        gt = os.path.join(args.data, f"{split}_gt.json.gz")
        if not (os.path.exists(eps) and os.path.exists(gt)):
            print(f"| {split} | missing | | | | | | |")
            continue
        for turn in (15, 30):
            imp = [vti, "dataset", "import", "r2r-ce", "--episodes", eps, "--gt", gt, "--group", "trajectory"]
            if turn != 15:
                imp += ["--turn-deg", str(turn)]
            blob = run(imp)
            for preset in PRESETS:
                recs = records(run([vti, "keyframes", "--preset", preset], blob))
                n = [len(r["keyframes"]) for r in recs]
                capped = sum(1 for r in recs if r["edtc"]["merged"] or r["edtc"]["truncated"])
                before = statistics.mean(r["edtc"]["events_before_cap"] + 1 for r in recs)
                print(f"| {split} | {len(recs)} | {turn}° | {preset} | {statistics.mean(n):.2f} | {max(n)} | {capped} | {before:.2f} |")

        # Throughput, one record per episode, native turns, reference preset (the acceptance pipe).
        with tempfile.TemporaryDirectory() as tmp:
            imported = os.path.join(tmp, "imported.jsonl")
            compressed = os.path.join(tmp, "keyframes.jsonl")
            imp = [vti, "dataset", "import", "r2r-ce", "--episodes", eps, "--gt", gt]
            with open(imported, "wb") as f:
                f.write(run(imp))
            with open(compressed, "wb") as f:
                f.write(run([vti, "keyframes", "--preset", "reference", imported]))
            n_eps = len(json.load(gzip.open(eps))["episodes"])
            pipe = f"'{vti}' dataset import r2r-ce --episodes '{eps}' --gt '{gt}' | '{vti}' keyframes --preset reference | '{vti}' describe > /dev/null"
            stages = {
                "import": lambda: run(imp),
                "keyframes (reference)": lambda: run([vti, "keyframes", "--preset", "reference", imported]),
                "keyframes (paper)": lambda: run([vti, "keyframes", "--preset", "paper", imported]),
                "describe": lambda: run([vti, "describe", compressed]),
                "whole pipe": lambda: subprocess.run(["bash", "-o", "pipefail", "-c", pipe], check=True),
            }
            for name, fn in stages.items():
                t = timed(fn, args.runs)
                throughput.append((split, n_eps, name, t))

    print(f"\n## Throughput (one record per episode; median of {args.runs} runs; {os.cpu_count()} cores)\n")
    print("| split | episodes | stage | seconds | episodes/s |")
    print("|---|---|---|---|---|")
    for split, n, name, t in throughput:
        print(f"| {split} | {n} | {name} | {t:.3f} | {n / t:,.0f} |")


if __name__ == "__main__":
    main()
