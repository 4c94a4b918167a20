"""Runs the coco-caption toolkit (pycocoevalcap 1.2) and `vti eval` on the same input and
compares every number: corpus scores and per-item scores.

Usage: .deps/venv/bin/python scripts/parity/parity_metrics.py INPUT [--references FILE] [--meteor]
           [--vti PATH] [--json OUT]

INPUT is what `vti eval` reads: vti records (JSON Lines with `instruction`, `references`) or a
JSON list of {prediction, references | reference}; --references joins an R2R-style file
([{path_id, instructions}]) by trajectory id. Needs Java, and pycocoevalcap (in .deps/venv, from
scripts/setup.sh).
BLEU, ROUGE-L and CIDEr-D must be equal; METEOR (with --meteor) is compared to 1e-6 when vti
reports it. Exits 1 on any mismatch. --json writes the toolkit's numbers (corpus and per item).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile


def norm(s):
    return " ".join(s.split())


def tid(o):
    for k in ("trajectory_id", "path_id"):
        if k in o:
            return str(o[k])
    src = o.get("source") or {}
    return str(src["trajectory_id"]) if "trajectory_id" in src else None


def load(path, refs_file):
    text = open(path, encoding="utf-8").read()
    objs = json.loads(text) if text.lstrip().startswith("[") else [json.loads(l) for l in text.splitlines() if l.strip()]
    table = None
    if refs_file:
        table = {str(e["path_id"]): [norm(x) for x in e["instructions"]] for e in json.load(open(refs_file))}
    items = []
    for o in objs:
        cand = o.get("instruction", o.get("prediction"))
        if table is not None:
            refs = table[tid(o)]
        elif "references" in o:
            refs = [norm(r) for r in o["references"]]
        else:
            refs = [norm(o["reference"])]
        items.append((norm(cand), refs))
    return items


def toolkit(items, meteor):
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.rouge.rouge import Rouge
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    tok = PTBTokenizer()
    gts = tok.tokenize({i: [{"caption": r} for r in refs] for i, (_, refs) in enumerate(items)})
    res = tok.tokenize({i: [{"caption": c}] for i, (c, _) in enumerate(items)})
    out = {"corpus": {}, "per_item": [{} for _ in items]}
    b, bs = Bleu(4).compute_score(gts, res, verbose=0)
    for k in range(4):
        out["corpus"][f"BLEU-{k + 1}"] = b[k]
        for i, v in enumerate(bs[k]):
            out["per_item"][i][f"BLEU-{k + 1}"] = v
    scorers = [("ROUGE-L", Rouge()), ("CIDEr", Cider())]
    if meteor:
        from pycocoevalcap.meteor.meteor import Meteor

        scorers.append(("METEOR", Meteor()))
    for name, sc in scorers:
        s, ss = sc.compute_score(gts, res)
        out["corpus"][name] = float(s)
        for i, v in enumerate(ss):
            out["per_item"][i][name] = float(v)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input")
    ap.add_argument("--references")
    ap.add_argument("--meteor", action="store_true")
    ap.add_argument("--vti", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "target", "release", "vti"))
    ap.add_argument("--json")
    args = ap.parse_args()

    items = load(args.input, args.references)
    ref = toolkit(items, args.meteor)
    if args.json:
        json.dump(ref, open(args.json, "w"), indent=1)

    with tempfile.TemporaryDirectory() as tmp:
        per_item = os.path.join(tmp, "items.jsonl")
        cmd = [args.vti, "eval", "--format", "json", "--per-item", per_item, args.input]
        if args.references:
            cmd += ["--references", args.references]
        ours = json.loads(subprocess.run(cmd, stdout=subprocess.PIPE, check=True).stdout)
        ours_items = [json.loads(l) for l in open(per_item)]

    bad = 0
    print(f"{len(items)} items\n\n| metric | pycocoevalcap | vti | equal |\n|---|---|---|---|")
    for name, theirs in ref["corpus"].items():
        mine = ours.get(name)
        tol = 1e-6 if name == "METEOR" else 0.0
        ok = mine is not None and abs(mine - theirs) <= tol
        same_items = mine is not None and all(
            o.get(name) is not None and abs(o[name] - t[name]) <= tol for o, t in zip(ours_items, ref["per_item"])
        )
        status = "yes" if ok and same_items else ("not computed by vti" if mine is None else "NO")
        if mine is not None and not (ok and same_items):
            bad += 1
        print(f"| {name} | {theirs!r} | {mine!r} | {status} |")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
