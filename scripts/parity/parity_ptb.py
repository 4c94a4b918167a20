"""Compares `vti tokenize` with the toolkit's PTB tokenizer (pycocoevalcap 1.2, Java) line by line.

Usage: .deps/venv/bin/python scripts/parity/parity_ptb.py FILE [--vti PATH] [--show N]
FILE has one caption per line. Needs Java, and pycocoevalcap (in .deps/venv, from
scripts/setup.sh).
Prints the number of lines that differ and the first N differences; exits 1 if any differ.
"""

import argparse
import os
import subprocess
import sys


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("file")
    ap.add_argument("--vti", default=os.path.join(os.path.dirname(__file__), "..", "..", "target", "release", "vti"))
    ap.add_argument("--show", type=int, default=20)
    args = ap.parse_args()
    from pycocoevalcap.tokenizer.ptbtokenizer import PTBTokenizer

    with open(args.file, encoding="utf-8") as f:
        lines = [" ".join(l.split()) for l in f.read().split("\n")]
    if lines and lines[-1] == "":
        lines.pop()
    ref = PTBTokenizer().tokenize({i: [{"caption": l}] for i, l in enumerate(lines)})
    ref = [ref[i][0] for i in range(len(lines))]
    out = subprocess.run([args.vti, "tokenize"], input="\n".join(lines).encode(), stdout=subprocess.PIPE, check=True)
    ours = out.stdout.decode().split("\n")[: len(lines)]
    diff = [(i, a, b) for i, (a, b) in enumerate(zip(ref, ours)) if a != b]
    print(f"{len(lines)} lines, {len(diff)} differ")
    for i, a, b in diff[: args.show]:
        print(f"line {i + 1}: {lines[i]!r}\n  toolkit: {a}\n  vti:     {b}")
    sys.exit(1 if diff else 0)


if __name__ == "__main__":
    main()
