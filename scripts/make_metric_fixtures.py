#!/usr/bin/env python3
"""Writes the golden metric fixtures the Rust tests compare with, using the coco-caption
toolkit itself (pycocoevalcap 1.2, Java).

Usage: scripts/make_metric_fixtures.py
Reads  tests/fixtures/metrics/items.json    our own instruction-like items
       tests/fixtures/metrics/sentences.txt our own tokenizer probes, one per line
Writes tests/fixtures/metrics/golden.json   corpus and per-item BLEU-1..4, METEOR, ROUGE-L, CIDEr
       tests/fixtures/metrics/ptb.json      [sentence, toolkit tokenisation] pairs
Needs Java and `pip install pycocoevalcap`. Floats are written with repr, so they round-trip.
"""

import json
import os
import sys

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
    print(f"wrote golden.json ({len(items)} items) and ptb.json ({len(lines)} sentences)")


if __name__ == "__main__":
    main()
