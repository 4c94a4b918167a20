"""VT-GRPO on the CPU, after the SFT bench's model: does `vti train grpo` raise the reward of
held-out tours, with the KL bounded and the gate moving, and what does the gate-contrastive term
add (the paper's "pure GRPO" row is alpha = 0)?

The data and the starting model are bench_sft.py's: synthetic two-room tours whose targets name
every event ("Turn left, walk forward, ..., then stop."), and variant (a) (overlays + VTMod, with
the [Action i] text) trained for its readout stage and then --tour-epochs on the whole tours
(bench_sft.py trains 6; fewer leave room for VT-GRPO to improve). VT-GRPO then runs on the
training tours with the authors' recipe except the learning rate (1e-6 moves a model this small
by nothing in a few dozen steps) and the batch, and the held-out tours are decoded greedily
before, during and after. The direction measure is bench_sft.py's: the share of held-out tours
whose turns all come right, in order, and the share of the targets' turns stated right at their
place.

Measured on this 2-core machine (2026-12-20, `--work` of bench_sft.py with its (a) readout model
and one epoch of tours; 50 steps of 8 prompts x 8 completions at lr 5e-5; the alpha 0.01 run
shared the cores with the test suite and ran before the vision tower was shared by the group):

  | model                | held-out reward | BLEU-4 | CIDEr-D | tours all turns right | turns right | max |KL| | gate norm | min |
  |----------------------|-----------------|--------|---------|-----------------------|-------------|----------|-----------|-----|
  | SFT (start)          | 1.0276          | 0.7754 | 5.864   | 5%                    | 77%         | -        | 0.160684  | -   |
  | VT-GRPO, alpha 0.01  | 1.2055          | 0.8943 | 7.719   | 32%                   | 76%         | 0.0243   | 0.160140  | 44  |
  | VT-GRPO, alpha 0     | 1.2221          | 0.9100 | 7.947   | 35%                   | 75%         | 0.0219   | 0.160158  | 17  |

Held-out reward at steps 10..50: alpha 0.01: 1.115, 1.108, 1.143, 1.202, 1.206; alpha 0: 1.115,
1.131, 1.137, 1.219, 1.222. One seed each: the two alphas are not told apart at this scale.

Usage: python3 scripts/bench/bench_grpo.py [--work DIR] [--sft DIR] [--alphas 0.01,0] [--lr X]
       [--batch N] [--group G] [--epochs N] [--tour-epochs N] [--vti PATH]
--work reuses a bench_sft.py folder (its tours and, with --sft, a model in it); without it the
tours and the SFT model are made first (about 10 minutes).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_sft  # noqa: E402  (the same tours, prompt, configuration and direction measure)

ROOT = bench_sft.ROOT


def held_out(vti, work, model, test):
    """Greedy instructions of `model` for the held-out tours, and the direction measure."""
    out = bench_sft.run([vti, "--workdir", "w", "describe", "--speaker", "vlm", "--model", model, "--prompt-file",
                         "prompt.txt", "--max-new-tokens", "80", "--frames", "overlay", "--vtmod", "on",
                         "test.jsonl"], work)
    texts = out.decode().splitlines()
    return bench_sft.score(texts, test)


def log_of(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--work")
    ap.add_argument("--sft", help="the starting model, relative to --work [made when not given]")
    ap.add_argument("--alphas", default="0.01,0")
    ap.add_argument("--lr", type=float, default=5e-5)
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--group", type=int, default=8)
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--eval-every", type=int, default=10)
    ap.add_argument("--tour-epochs", type=int, default=1)
    ap.add_argument("--train", type=int, default=400)
    ap.add_argument("--test", type=int, default=40)
    ap.add_argument("--vti")
    a = ap.parse_args()
    start = time.time()
    vti = a.vti
    if not vti:
        bench_sft.run(["cargo", "build", "--release", "--quiet"], ROOT)
        vti = os.path.join(ROOT, "target/release/vti")
    vti = os.path.abspath(vti)
    work = a.work or tempfile.mkdtemp(prefix="vti-bench-grpo-")
    os.makedirs(os.path.join(work, "videos"), exist_ok=True)
    bench_sft.tours(vti, work, range(1, a.train + 1), "64x48", 2, "train.jsonl")
    test = bench_sft.tours(vti, work, range(10001, 10001 + a.test), "64x48", 2, "test.jsonl")
    with open(os.path.join(work, "prompt.txt"), "w") as f:
        f.write(bench_sft.PROMPT + "\n")
    sft = a.sft
    if not sft:
        with open(os.path.join(work, "config.json"), "w") as f:
            json.dump(bench_sft.CONFIG, f)
        train = [json.loads(line) for line in open(os.path.join(work, "train.jsonl"))]
        bench_sft.run([vti, "train", "init", "--config", "config.json", "--train-tokenizer", "train.jsonl",
                       "--vocab", "400", "--min-pixels", "1024", "--out", "init"], work)
        bench_sft.frames_alone(train, os.path.join(work, "frames_train.jsonl"))
        common = ["--batch", "2", "--lr", "2e-4", "--vtmod-lr", "2e-3", "--save-every", "0", "--prompt-file",
                  "prompt.txt", "--frames", "overlay"]
        bench_sft.run([vti, "--workdir", "w", "train", "sft", "frames_train.jsonl", "--model", "init", "--out",
                       "runs/grpo-sft-frames", "--epochs", "1", "--vtmod", "new", "--vtmod-block", "1"] + common,
                      work)
        bench_sft.run([vti, "--workdir", "w", "train", "sft", "train.jsonl", "--model", "runs/grpo-sft-frames/final",
                       "--out", "runs/grpo-sft", "--epochs", str(a.tour_epochs), "--vtmod", "auto"] + common, work)
        sft = "runs/grpo-sft/final"
    print(f"starting model {sft}; data ready in {time.time() - start:.0f} s", file=sys.stderr)
    before = held_out(vti, work, sft, test)
    rows = [("SFT (start)", None, before, None)]
    for alpha in a.alphas.split(","):
        t0 = time.time()
        out = f"runs/grpo-alpha{alpha}"
        bench_sft.run([vti, "--workdir", "w", "train", "grpo", "train.jsonl", "--model", sft, "--out", out,
                       "--alpha", alpha, "--lr", str(a.lr), "--batch", str(a.batch), "--group", str(a.group),
                       "--epochs", str(a.epochs), "--eval", "test.jsonl", "--eval-every", str(a.eval_every),
                       "--prompt-file", "prompt.txt", "--frames", "overlay"], work)
        log = log_of(os.path.join(work, out, "log.jsonl"))
        after = held_out(vti, work, os.path.join(out, "current"), test)
        rows.append((f"VT-GRPO, alpha {alpha}", log, after, time.time() - t0))
        print(f"  alpha {alpha}: {time.time() - t0:.0f} s, curve in {os.path.join(work, out, 'current/reward.png')}",
              file=sys.stderr)

    state = json.load(open(os.path.join(work, f"runs/grpo-alpha{a.alphas.split(',')[0]}",
                                        "current/trainer_state.json")))
    first = state["before"]
    print("\n| model | held-out reward | BLEU-4 | CIDEr-D | tours with every turn right | turns right "
          "| max abs KL | gate norm | minutes |\n|---|---|---|---|---|---|---|---|---|")
    print(f"| SFT (start) | {first['reward']:.4f} | {first['bleu4']:.4f} | {first['cider']:.3f} | "
          f"{before[0]:.0%} | {before[1]:.0%} | - | {state['gate_norm_before']:.6f} | - |")
    for label, log, (tours, per_turn), seconds in rows[1:]:
        last = [l["eval"] for l in log if "eval" in l][-1]
        kl = max(abs(l["kl"]) for l in log)
        print(f"| {label} | {last['reward']:.4f} | {last['bleu4']:.4f} | {last['cider']:.3f} | {tours:.0%} | "
              f"{per_turn:.0%} | {kl:.4f} | {log[-1]['gate_norm']:.6f} | {seconds / 60:.0f} |")
    for label, log, _, _ in rows[1:]:
        curve = [(l["step"], round(l["eval"]["reward"], 4)) for l in log if "eval" in l]
        train = [round(l["reward"]["mean"], 3) for l in log]
        print(f"\n{label}: held-out reward by step {curve}\n  training reward per step {train}")
    print(f"\nwall time {time.time() - start:.0f} s; work in {work}")


if __name__ == "__main__":
    main()
