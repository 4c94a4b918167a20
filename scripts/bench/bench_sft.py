"""The paper's Table 3 in miniature, on the CPU: does a small Qwen3-VL trained with `vti train sft`
learn the route from the frames, and do the visual trajectory prompts and VTMod matter?

Synthetic tours (`vti synth`, random two-room floor plans and routes) go through keyframes and
render. Keyframe k's overlay and mask show event k, so each target names the true events one
phrase each, in order ("Turn left, walk forward, turn right, walk forward, then stop."). A
rotation in place is a turn whatever its angle (its keyframe shows the rotation arrow); an event
that walks is a turn when it nets 45 degrees or more (its ribbon bends). The built-in speaker's
text is not used: it merges, drops and renames turns, so it cannot be read off the frames one to
one. A random model (`vti train init`, its tokenizer trained on the training targets) is trained
on tours of some seeds and greedy-decodes tours of other seeds. The score is the share of unseen
tours whose instruction names every turn of the target in the right direction and order (the
sequence of "left", "right" and "around" in the text), and beside it the share of the targets'
turns stated right at their place. Variants:

  (a) overlays + VTMod   (b) overlays, no VTMod   (c) clean frames, no VTMod   (d) untrained

each with the `[Action i: …]` text in the prompt and without it (without it only the frames,
and VTMod's masks, carry the route).

The recipe has two stages, both plain `vti train sft` runs with the variant's frames and VTMod:
  1. readout: every keyframe of every training tour alone, with its event's phrase as the target
     ("Turn left."), one epoch (about 3100 samples); the table's first column is the share of the
     unseen tours' keyframes (300) read right;
  2. tours: the whole tours, from the readout model (its VTMod continued), 6 epochs.
Why: trained on whole tours from random weights, the model never learns to read the frames at
all. It settles on the text's prior (turns and walks alternating, the right length) at a loss of
about 0.12 a token and states turns at chance: 10 % of tours in 1200 steps, and no better with a
4000-step schedule, a smaller rotary base, empty `[Action i: ]` markers between frames, every
prefix of every tour, or a 6-layer decoder (one-off runs, 2026-12-19). Once single frames are
read, the same tours are learnt. The batch is 2 (more steps beat bigger batches from random
weights); the learning rate 2e-4 (at 2e-3 the model settles on the text's prior within a hundred
steps); VTMod gets ten times that (the authors' ratio is 17), since its gate starts at 0.002 and
at the model's rate does not move.

Measured on this 2-core machine (2026-12-19/20, defaults: 400 training tours, 40 unseen tours
with 3.7 turns each; the cells were run one by one with this script's commands (--variants, and
(b) and (c) with text by hand from the same readout models) beside other jobs, so the times, which
cover both stages, are long):

  | variant                | frames read alone | with [Action i] text  | without                 |
  |------------------------|-------------------|-----------------------|-------------------------|
  | overlays + VTMod       | 99 %              | 90 % (98 % of turns; 26 min) | 100 % (100 % of turns; 30 min) |
  | overlays, no VTMod     | 99 %              | 92 % (98 % of turns; 15 min) | 98 % (99 % of turns; 8 min) |
  | clean frames, no VTMod | 51 %              | 68 % (84 % of turns; 7 min) | 15 % (58 % of turns; 12 min) |
  | untrained              | -                 | 0 %                   | 0 %                     |

Without the action text the overlays carry the route: (a) meets the paper-scale goal of 90 %
(it gets every turn of every unseen tour), (b) nearly, and clean frames, which show no route,
stay near chance (a keyframe alone is "walk forward" half the time, so 51 % is what guessing
that gives). VTMod's masks add the last tours here. With the action text the model also leans
on the text, whose wording (a 30-degree rotation, combos) does not always say what the
canonical target says, and (a) and (b) get fewer tours right than from the frames alone.

Usage: python3 scripts/bench/bench_sft.py [--train N] [--test N] [--epochs N] [--readout-epochs N]
       [--batch N] [--lr X] [--vtmod-lr X] [--rooms N] [--size WxH] [--variants a,b-noact,…]
       [--vti PATH] [--keep DIR]
Builds the release binary first unless --vti is given. Prints a table and the wall time.
"""

import argparse
import json
import os
import random
import re
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PROMPT = "Describe the route."
CONFIG = {
    "architectures": ["Qwen3VLForConditionalGeneration"], "model_type": "qwen3_vl",
    "image_token_id": 0, "video_token_id": 0, "vision_start_token_id": 0, "vision_end_token_id": 0,
    "tie_word_embeddings": False,
    "text_config": {
        "head_dim": 32, "hidden_act": "silu", "hidden_size": 128, "initializer_range": 0.02,
        "intermediate_size": 256, "max_position_embeddings": 8192, "num_attention_heads": 4,
        "num_hidden_layers": 3, "num_key_value_heads": 2, "rms_norm_eps": 1e-6, "vocab_size": 64,
        "rope_parameters": {"mrope_interleaved": True, "mrope_section": [8, 4, 4], "rope_type": "default",
                            "rope_theta": 5000000},
    },
    "vision_config": {
        "deepstack_visual_indexes": [1, 2, 3], "depth": 4, "hidden_act": "gelu_pytorch_tanh",
        "hidden_size": 64, "intermediate_size": 128, "num_heads": 4, "num_position_embeddings": 64,
        "out_hidden_size": 128, "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2,
    },
}
VARIANTS = {
    "a": ("overlays + VTMod", ["--frames", "overlay", "--vtmod", "new", "--vtmod-block", "1"]),
    "b": ("overlays, no VTMod", ["--frames", "overlay", "--vtmod", "off"]),
    "c": ("clean frames, no VTMod", ["--frames", "clean", "--vtmod", "off"]),
}


def run(cmd, cwd, stdin=None):
    p = subprocess.run(cmd, input=stdin, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, check=False)
    if p.returncode != 0:
        sys.exit(f"bench: {' '.join(cmd)} failed: {p.stderr.decode().strip()}")
    return p.stdout


def phrase(event):
    """The canonical words for one event, as its keyframe shows it: a rotation in place gets the
    rotation arrow whatever its angle, so it is a turn; an event that walks gets the ribbon, and
    is a turn only when it nets 45 degrees or more."""
    turn = event["turn_deg"]
    if event["kind"] in ("left", "right") and turn != 0:
        return "turn left" if turn > 0 else "turn right"
    if turn >= 45:
        return "turn left"
    if turn <= -45:
        return "turn right"
    return "walk forward"


def sentence(phrases, end):
    words = ", ".join(phrases)
    return words[0].upper() + words[1:] + end


def target(record):
    """One phrase per event, in order, so that the k-th phrase is what keyframe k shows."""
    return sentence([phrase(e) for e in record["events"]], ", then stop.")


def tours(vti, work, seeds, size, rooms, name):
    """Records of tours with these seeds, rendered (or kept from an earlier run in `work`), with
    canonical targets from the true events."""
    path = os.path.join(work, name)
    records = []
    if os.path.exists(path):
        with open(path) as f:
            records = [json.loads(l) for l in f]
    if len(records) != len(seeds):
        records = []
        for s in seeds:
            truth = run([vti, "synth", "--seed", str(s), "--rooms", str(rooms), "--size", size, "--fps", "2",
                         "--views", f"views/{s}", f"videos/{s}.mp4"], work)
            kf = run([vti, "keyframes"], work, truth)
            rendered = run([vti, "--workdir", "w", "render", "--views", f"views/{s}"], work, kf)
            records += [json.loads(line) for line in rendered.decode().splitlines()]
    for r in records:
        r["instruction"] = target(r)
    with open(path, "w") as f:
        f.writelines(json.dumps(r) + "\n" for r in records)
    return records


def turns(text):
    return re.findall(r"\b(left|right|around)\b", text.lower())


def score(texts, targets):
    """The share of tours whose turns all come right, in order, and the share of the targets'
    turns stated right at their place."""
    tours = sum(turns(t) == turns(r["instruction"]) for t, r in zip(texts, targets)) / len(targets)
    said = [(turns(t), turns(r["instruction"])) for t, r in zip(texts, targets)]
    right = sum(sum(a == b for a, b in zip(got, want)) for got, want in said)
    return tours, right / max(1, sum(len(want) for _, want in said))


def frames_alone(records, path):
    """The readout stage's samples: every keyframe that shows an event, alone, with that event's
    phrase as the target ("Turn left."), in a fixed shuffled order."""
    samples = []
    for r in records:
        for k, event in enumerate(r["events"][:len(r["keyframes"])]):
            samples.append(dict(r, id=f"{r['id']}-{k}", keyframes=[r["keyframes"][k]],
                                instruction=sentence([phrase(event)], ".")))
    random.Random(0).shuffle(samples)
    with open(path, "w") as f:
        f.writelines(json.dumps(s) + "\n" for s in samples)
    return samples


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--train", type=int, default=400)
    ap.add_argument("--test", type=int, default=40)
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--lr", type=float, default=2e-4)
    ap.add_argument("--vtmod-lr", type=float, default=2e-3)
    ap.add_argument("--size", default="64x48")
    ap.add_argument("--rooms", type=int, default=2)
    ap.add_argument("--vti")
    ap.add_argument("--keep", help="work folder; its tours are reused when it has them")
    ap.add_argument("--readout-epochs", type=int, default=1, help="epochs of the frames-alone stage")
    ap.add_argument("--variants", default="a,b,c,d,a-noact,b-noact,c-noact,d-noact",
                    help="cells to run: a, b, c, d (untrained), with -noact for no action text")
    a = ap.parse_args()
    wanted = set(a.variants.split(","))
    start = time.time()
    vti = a.vti
    if not vti:
        run(["cargo", "build", "--release", "--quiet"], ROOT)
        vti = os.path.join(ROOT, "target/release/vti")
    vti = os.path.abspath(vti)
    work = a.keep or tempfile.mkdtemp(prefix="vti-bench-sft-")
    os.makedirs(os.path.join(work, "videos"), exist_ok=True)
    train = tours(vti, work, range(1, a.train + 1), a.size, a.rooms, "train.jsonl")
    test = tours(vti, work, range(10001, 10001 + a.test), a.size, a.rooms, "test.jsonl")
    print(f"targets name {sum(len(turns(r['instruction'])) for r in test) / len(test):.1f} turns a tour",
          file=sys.stderr)
    with open(os.path.join(work, "prompt.txt"), "w") as f:
        f.write(PROMPT + "\n")
    with open(os.path.join(work, "config.json"), "w") as f:
        json.dump(CONFIG, f)
    run([vti, "train", "init", "--config", "config.json", "--train-tokenizer", "train.jsonl", "--vocab", "400",
         "--min-pixels", "1024", "--out", "init"], work)
    prepared = time.time()
    print(f"{a.train} training tours, {a.test} unseen; data in {prepared - start:.0f} s", file=sys.stderr)

    frames_alone(train, os.path.join(work, "frames_train.jsonl"))
    frames_test = frames_alone(test, os.path.join(work, "frames_test.jsonl"))

    def sft(data, model, out, epochs, flags):
        run([vti, "--workdir", "w", "train", "sft", data, "--model", model, "--out", out, "--epochs", str(epochs),
             "--batch", str(a.batch), "--lr", str(a.lr), "--vtmod-lr", str(a.vtmod_lr), "--save-every", "0",
             "--prompt-file", "prompt.txt"] + flags, work)

    def describe(model, data, extra, tokens=80):
        out = run([vti, "--workdir", "w", "describe", "--speaker", "vlm", "--model", model, "--prompt-file",
                   "prompt.txt", "--max-new-tokens", str(tokens), data] + extra, work)
        return out.decode().splitlines()

    rows = []
    for key, (label, flags) in VARIANTS.items():
        cells = [t for t in (True, False) if key + ("" if t else "-noact") in wanted]
        if not cells:
            continue
        shown = flags[:2] + (["--vtmod", "off"] if "off" in flags else ["--vtmod", "on"])
        t0 = time.time()
        readout = f"runs/{key}-frames"
        sft("frames_train.jsonl", "init", readout, a.readout_epochs, flags)
        texts = describe(f"{readout}/final", "frames_test.jsonl", shown, tokens=8)
        read = sum(t.strip() == r["instruction"] for t, r in zip(texts, frames_test)) / len(frames_test)
        readout_s = time.time() - t0
        print(f"  {label:24s} frames alone: {read:.0%} read right ({readout_s:.0f} s)", file=sys.stderr)
        # The tours continue from the readout model (its VTMod included).
        tour_flags = flags[:2] + (["--vtmod", "off"] if "off" in flags else ["--vtmod", "auto"])
        for action_text in cells:
            text_flag = [] if action_text else ["--no-action-text"]
            t1 = time.time()
            out = f"runs/{key}{'' if action_text else '-noact'}"
            sft("train.jsonl", f"{readout}/final", out, a.epochs, tour_flags + text_flag)
            texts = describe(f"{out}/final", "test.jsonl", shown + text_flag)
            rows.append((label, action_text, score(texts, test), readout_s + time.time() - t1, read))
            print(f"  {label:24s} action text {'on ' if action_text else 'off'}: {rows[-1][2][0]:.0%} of tours, "
                  f"{rows[-1][2][1]:.0%} of turns ({time.time() - t1:.0f} s)", file=sys.stderr)
    for action_text in (True, False):
        if "d" + ("" if action_text else "-noact") in wanted:
            texts = describe("init", "test.jsonl", ["--vtmod", "off"] + ([] if action_text else ["--no-action-text"]))
            rows.append(("untrained", action_text, score(texts, test), 0.0, None))

    def cell(label, action_text):
        got = [r for r in rows if r[0] == label and r[1] == action_text]
        if not got:
            return "not run"
        (tours, per_turn), seconds = got[0][2], got[0][3]
        return f"{tours:.0%} ({per_turn:.0%} of turns; {seconds / 60:.0f} min)"

    def read(label):
        got = [r[4] for r in rows if r[0] == label and r[4] is not None]
        return f"{got[0]:.0%}" if got else "-"
    print("\ntours with every turn right (turns right at their place; training time of both stages)\n"
          "| variant | frames read alone | with [Action i] text | without |\n|---|---|---|---|")
    for label in [v[0] for v in VARIANTS.values()] + ["untrained"]:
        print(f"| {label} | {read(label)} | {cell(label, True)} | {cell(label, False)} |")
    print(f"\nwall time {time.time() - start:.0f} s; work in {work}")


if __name__ == "__main__":
    main()
