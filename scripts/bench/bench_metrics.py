"""`vti eval` against the coco-caption toolkit (pycocoevalcap 1.2) on the same corpus, same run.

Usage: .deps/venv/bin/python scripts/bench/bench_metrics.py [DATA_DIR] [--items 2000] [--runs 5] [--vti PATH]

Builds a corpus of N candidates x 3 references from R2R-CE train (DATA_DIR, default
../shared/data/r2r-ce): the built-in speaker's instruction for each trajectory as the
candidate, its three human instructions as references. Times the toolkit's tokenizer, BLEU,
METEOR, ROUGE-L and CIDEr-D (in process, Java start-up included, as users run it) and `vti eval`
(the whole command), checks that the shared metrics are identical, and prints the ratios.
Needs Java, and pycocoevalcap (in .deps/venv, from scripts/setup.sh).
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "parity"))
from parity_metrics import norm  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", nargs="?", default=os.path.join(HERE, "..", "..", "..", "shared", "data", "r2r-ce"))
    ap.add_argument("--items", type=int, default=2000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--vti", default=os.path.join(HERE, "..", "..", "target", "release", "vti"))
    args = ap.parse_args()
    eps = os.path.join(args.data, "train.json.gz")
    if not os.path.exists(eps):
        sys.exit(f"bench: {eps} not found (pass the R2R-CE data directory)")

    imp = subprocess.run([args.vti, "dataset", "import", "r2r-ce", "--episodes", eps, "--group", "trajectory"], stdout=subprocess.PIPE, check=True).stdout
    desc = subprocess.run([args.vti, "describe", "--format", "jsonl"], input=imp, stdout=subprocess.PIPE, check=True).stdout
    recs = [json.loads(l) for l in desc.decode().splitlines()]
    recs = [r for r in recs if len(r["references"]) >= 3][: args.items]
    items = [(norm(r["instruction"]), [norm(x) for x in r["references"][:3]]) for r in recs]

    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.meteor.meteor import Meteor
    from pycocoevalcap.rouge.rouge import Rouge
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    times = {}
    t0 = time.perf_counter()
    tok = PTBTokenizer()
    gts = tok.tokenize({i: [{"caption": r} for r in refs] for i, (_, refs) in enumerate(items)})
    res = tok.tokenize({i: [{"caption": c}] for i, (c, _) in enumerate(items)})
    times["tokenizer"] = time.perf_counter() - t0
    theirs = {}
    for name, make in [("BLEU", lambda: Bleu(4)), ("METEOR", Meteor), ("ROUGE-L", Rouge), ("CIDEr", Cider)]:
        t = time.perf_counter()
        sc = make()
        if name == "BLEU":
            s, _ = sc.compute_score(gts, res, verbose=0)
            for k in range(4):
                theirs[f"BLEU-{k + 1}"] = s[k]
        else:
            s, _ = sc.compute_score(gts, res)
            theirs[name] = float(s)
        times[name] = time.perf_counter() - t
    toolkit_all = sum(times.values())
    toolkit_shared = toolkit_all - times["METEOR"]

    def time_vti(path, *extra):
        runs, out = [], None
        for _ in range(args.runs):
            t = time.perf_counter()
            out = subprocess.run([args.vti, "eval", "--format", "json", *extra, path], stdout=subprocess.PIPE, check=True).stdout
            runs.append(time.perf_counter() - t)
        return statistics.median(runs), json.loads(out)

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "pred.json")
        json.dump([{"prediction": c, "references": r} for c, r in items], open(path, "w"))
        vti_all, ours = time_vti(path)
        vti_shared, _ = time_vti(path, "--meteor-data", os.path.join(tmp, "none"))

    print(f"{len(items)} candidates x 3 references; {os.cpu_count()} cores\n")
    print("| step | pycocoevalcap s |\n|---|---|")
    for k, v in times.items():
        print(f"| {k} | {v:.3f} |")
    print(f"| total (with METEOR) | {toolkit_all:.3f} |\n")
    print(f"vti eval, whole command, median of {args.runs}: {vti_all:.3f} s with METEOR, {vti_shared:.3f} s without")
    print(f"speed-up, all metrics the toolkit computes here (tokenizer, BLEU, METEOR, ROUGE-L, CIDEr): {toolkit_all / vti_all:.1f}x")
    print(f"speed-up without METEOR on either side: {toolkit_shared / vti_shared:.1f}x\n")
    print("| metric | pycocoevalcap | vti | identical |\n|---|---|---|---|")
    bad = 0
    for k, v in theirs.items():
        mine = ours.get(k)
        same = mine == v
        bad += mine is not None and not same
        print(f"| {k} | {v!r} | {mine!r} | {'yes' if same else ('n/a' if mine is None else 'NO')} |")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
