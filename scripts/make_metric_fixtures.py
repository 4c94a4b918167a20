#!/usr/bin/env python3
"""Writes the golden metric fixtures the Rust tests compare with, using the coco-caption
toolkit itself (pycocoevalcap 1.2, Java).

Usage: scripts/make_metric_fixtures.py
Reads  tests/fixtures/metrics/items.json    our own instruction-like items
       tests/fixtures/metrics/sentences.txt our own tokenizer probes, one per line
Writes tests/fixtures/metrics/golden.json   corpus and per-item BLEU-1..4, METEOR, ROUGE-L, CIDEr
       tests/fixtures/metrics/ptb.json      [sentence, toolkit tokenisation] pairs
       tests/fixtures/metrics/meteor_norm.json  [line, METEOR -norm output] pairs (raw and tokenised lines)
Needs Java (with javac) and `pip install pycocoevalcap`. Floats are written with repr, so they
round-trip.
"""

import json
import os
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from parity_metrics import norm, toolkit  # noqa: E402

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "fixtures", "metrics")


def main():
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    items = json.load(open(os.path.join(HERE, "items.json"), encoding="utf-8"))
    pairs = [(norm(i["prediction"]), [norm(r) for r in i["references"]]) for i in items]
    out = toolkit(pairs, meteor=True)
    for row, item in zip(out["per_item"], items):
        row["id"] = item["id"]
    json.dump(out, open(os.path.join(HERE, "golden.json"), "w"), indent=1)

    lines = [norm(l) for l in open(os.path.join(HERE, "sentences.txt"), encoding="utf-8").read().split("\n") if l.strip()]
    tok = PTBTokenizer().tokenize({i: [{"caption": l}] for i, l in enumerate(lines)})
    json.dump([[l, tok[i][0]] for i, l in enumerate(lines)], open(os.path.join(HERE, "ptb.json"), "w"), indent=1, ensure_ascii=False)

    # METEOR's normaliser on the raw probes and on their PTB tokenisations, via the jar's classes.
    import pycocoevalcap.meteor.meteor as m

    jar = os.path.join(os.path.dirname(m.__file__), "meteor-1.5.jar")
    norm_in = lines + [tok[i][0] for i in range(len(lines))]
    with tempfile.TemporaryDirectory() as tmp:
        probe = os.path.join(os.path.dirname(os.path.abspath(__file__)), "MeteorProbe.java")
        subprocess.run(["javac", "-d", tmp, "-cp", jar, probe], check=True)
        out = subprocess.run(["java", "-cp", f"{jar}:{tmp}", "MeteorProbe", "norm"], input="\n".join(norm_in).encode(), stdout=subprocess.PIPE, check=True)
    normed = out.stdout.decode("utf-8").split("\n")[: len(norm_in)]
    json.dump([[a, b] for a, b in zip(norm_in, normed)], open(os.path.join(HERE, "meteor_norm.json"), "w"), indent=1, ensure_ascii=False)
    print(f"wrote golden.json ({len(items)} items), ptb.json ({len(lines)} sentences), meteor_norm.json ({len(norm_in)} lines)")


if __name__ == "__main__":
    main()
