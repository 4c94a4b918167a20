"""VT-GRPO's reward throughput: completions scored per second with all five metrics (BLEU-1,
BLEU-4, METEOR, ROUGE-L, CIDEr-D), vti's native reward against METEOR alone in the METEOR 1.5 jar
called the authors' way (pycocoevalcap's protocol: one Java process on stdin/stdout, one SCORE and
EVAL exchange per completion, as their reward scores each completion).

Real texts: R2R-CE train (../shared/data/r2r-ce). CIDEr-D's document frequencies come from all its
trajectories (one document each); each group is G completions (instructions of G other
trajectories, so that the scores spread) against one trajectory's references.

The jar's side tokenises as pycocoevalcap's fallback does (lower case, punctuation split off);
the Java PTB tokenizer it normally runs first would only add to its time. The JVM's start and
table loading are timed apart from the scoring, as is vti's loading.

Measured on this 2-core machine (2026-12-20, defaults: 100 groups of 8): the jar 349 completions/s
(METEOR alone, 5.0 s to start), vti 2858 completions/s (all five metrics, 0.8 s to load): 8.2x.
With 20 groups, before the JVM's compiler warms up: 150 against 1364, 9.1x.

Usage: python3 scripts/bench/bench_reward.py [--groups 100] [--group 8] [--vti-example PATH]
       [--meteor DIR] [--java java]
Builds `cargo build --release --example bench_reward` unless --vti-example is given.
"""

import argparse
import gzip
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DATA = os.path.join(ROOT, "..", "shared", "data", "r2r-ce", "train.json.gz")


def trajectories():
    """R2R-CE train's instructions, by trajectory."""
    by = {}
    for e in json.load(gzip.open(DATA))["episodes"]:
        by.setdefault(e["trajectory_id"], []).append(e["instruction"]["instruction_text"].strip())
    return [v for _, v in sorted(by.items(), key=lambda kv: int(kv[0]))]


def simple_tokens(text):
    return " ".join(re.findall(r"[a-z0-9']+", text.lower()))


def jar_side(java, jar, groups):
    """Seconds to start the jar, and to score every completion with one SCORE/EVAL exchange each."""
    t0 = time.time()
    p = subprocess.Popen([java, "-jar", "-Xmx2G", jar, "-", "-", "-stdio", "-l", "en", "-norm"],
                         cwd=os.path.dirname(jar), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                         stderr=subprocess.DEVNULL, text=True, bufsize=1)

    def exchange(hyp, refs):
        p.stdin.write("SCORE ||| " + " ||| ".join(refs) + " ||| " + hyp + "\n")
        p.stdin.flush()
        stats = p.stdout.readline().strip()
        p.stdin.write("EVAL ||| " + stats + "\n")
        p.stdin.flush()
        item = float(p.stdout.readline())
        p.stdout.readline()  # the corpus score
        return item

    exchange("walk", ["walk"])  # the first exchange waits for the tables to load
    started = time.time() - t0
    t1 = time.time()
    n = 0
    for completions, refs in groups:
        r = [simple_tokens(x) for x in refs]
        for c in completions:
            exchange(simple_tokens(c).replace("|||", "") or ".", r)
            n += 1
    seconds = time.time() - t1
    p.stdin.close()
    p.wait()
    return started, n, seconds


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--groups", type=int, default=100)
    ap.add_argument("--group", type=int, default=8)
    ap.add_argument("--vti-example")
    ap.add_argument("--meteor", default=os.path.expanduser("~/.local/share/vti/meteor"))
    ap.add_argument("--java", default="java")
    a = ap.parse_args()
    example = a.vti_example
    if not example:
        subprocess.run(["cargo", "build", "--release", "--quiet", "--example", "bench_reward"], cwd=ROOT, check=True)
        example = os.path.join(ROOT, "target", "release", "examples", "bench_reward")
    trajs = trajectories()
    rng = random.Random(0)
    groups = []
    for i in rng.sample(range(len(trajs)), a.groups):
        others = [trajs[j][0] for j in rng.sample(range(len(trajs)), a.group) if j != i]
        while len(others) < a.group:
            others.append(trajs[(i + len(others) + 1) % len(trajs)][0])
        groups.append((others, trajs[i]))
    work = tempfile.mkdtemp(prefix="vti-bench-reward-")
    with open(os.path.join(work, "corpus.jsonl"), "w") as f:
        f.writelines(json.dumps(t) + "\n" for t in trajs)
    with open(os.path.join(work, "groups.jsonl"), "w") as f:
        f.writelines(json.dumps({"completions": c, "references": r}) + "\n" for c, r in groups)
    cache = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "vti")
    out = subprocess.run([example, os.path.join(work, "corpus.jsonl"), os.path.join(work, "groups.jsonl"),
                          a.meteor, cache], capture_output=True, text=True, check=True).stdout
    ours = json.loads(out.strip().splitlines()[-1])
    started, n, seconds = jar_side(a.java, os.path.join(a.meteor, "meteor-1.5.jar"), groups)
    theirs = n / seconds
    print(f"{a.groups} groups of {a.group} R2R-CE completions, {len(trajs)} trajectories for CIDEr-D\n"
          "| side | metrics | load s | completions/s |\n|---|---|---|---|\n"
          f"| METEOR 1.5 jar, one exchange per completion | METEOR | {started:.1f} | {theirs:.1f} |\n"
          f"| vti's reward (one call per group) | all five | {ours['load_s']:.1f} | {ours['per_second']:.1f} |\n"
          f"| vti / jar | | | {ours['per_second'] / theirs:.1f}x |\n"
          f"mean reward {ours['mean_reward']:.4f}")


if __name__ == "__main__":
    main()
