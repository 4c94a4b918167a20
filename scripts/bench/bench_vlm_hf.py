"""vti's instruction model against transformers, side by side, on the same random Hub-layout
checkpoints, the same prompt and the same images: prefill seconds (vision tower, prompt and the
first token), decode tokens per second, the whole command's seconds and its peak resident memory,
and whether the greedy tokens agree.

Shapes (random weights, transformers' own initialisation, saved with `save_pretrained`):
  tiny  the test fixtures' size (text 64 wide, 3 layers; vision 4 blocks of 32)
  408m  text 2048 wide, 4 layers, 16 heads on 8 KV heads, MLP 6144; vision 8 blocks of 1024
        (three DeepStack taps): 408M parameters, the shapes issue 15 was measured on
  2b    Qwen3-VL-2B's widths with 8 of its 28 text layers and 8 of its 24 vision blocks

Each side runs in a process of its own, f32, with the same number of threads, and describes the
record twice; the second answer's times count (the first pays one-off costs), the command's
seconds and peak memory are the whole process's. transformers (sdpa attention): prefill is
`generate(max_new_tokens=1)` (image processing included), decoding the rest of
`generate(max_new_tokens=N+1)` after it. vti: `vti describe --speaker vlm --timings`, which says
both. Stop tokens are ignored so that both decode N tokens.

Then vti alone describes `--batch` records (1 to `--images` frames each) one at a time and
all together (`--batch-size`): seconds, new tokens per second, and whether the texts agree.

Usage: /tmp/tv/bin/python scripts/bench/bench_vlm_hf.py [--shapes tiny,408m] [--new-tokens 32]
       [--threads 2] [--images 3] [--size 256] [--batch 8] [--vti PATH] [--keep DIR]
Needs torch and transformers 5 (see scripts/README.md). Builds the release binary unless --vti.
"""

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
PROMPT = ("You are shown the keyframes of a walk through a house, with the action between each pair. "
          "Write one instruction that a person could follow from the first frame to the last, naming "
          "the rooms, the turns and where to stop.")
ACTIONS = ["go forward for 2.25m", "turn left for 90 degrees", "walk up the stairs for 3m",
           "turn right for 60 degrees", "go forward for 1.5m"]


def text_config(**kw):
    c = {"attention_bias": False, "head_dim": 16, "hidden_act": "silu", "hidden_size": 64,
         "intermediate_size": 96, "max_position_embeddings": 4096, "num_attention_heads": 4,
         "num_hidden_layers": 3, "num_key_value_heads": 2, "rms_norm_eps": 1e-6,
         "rope_parameters": {"mrope_interleaved": True, "mrope_section": [4, 2, 2], "rope_type": "default",
                             "rope_theta": 5000000},
         "vocab_size": 1024}
    c.update(kw)
    return c


def vision_config(**kw):
    c = {"deepstack_visual_indexes": [1, 2], "depth": 4, "hidden_act": "gelu_pytorch_tanh", "hidden_size": 32,
         "in_channels": 3, "intermediate_size": 48, "num_heads": 2, "num_position_embeddings": 16,
         "out_hidden_size": 64, "patch_size": 16, "spatial_merge_size": 2, "temporal_patch_size": 2}
    c.update(kw)
    return c


QWEN_ROPE = {"mrope_interleaved": True, "mrope_section": [24, 20, 20], "rope_type": "default",
             "rope_theta": 5000000}
SHAPES = {
    "tiny": (text_config(), vision_config()),
    "408m": (text_config(hidden_size=2048, intermediate_size=6144, num_attention_heads=16, num_key_value_heads=8,
                         head_dim=128, num_hidden_layers=4, rope_parameters=QWEN_ROPE),
             vision_config(hidden_size=1024, intermediate_size=4096, num_heads=16, depth=8,
                           deepstack_visual_indexes=[1, 3, 5], num_position_embeddings=2304,
                           out_hidden_size=2048)),
    "2b": (text_config(hidden_size=2048, intermediate_size=6144, num_attention_heads=16, num_key_value_heads=8,
                       head_dim=128, num_hidden_layers=8, rope_parameters=QWEN_ROPE, tie_word_embeddings=True),
           vision_config(hidden_size=1024, intermediate_size=4096, num_heads=16, depth=8,
                         deepstack_visual_indexes=[2, 4, 6], num_position_embeddings=2304,
                         out_hidden_size=2048)),
}


def checkpoint(model_dir, tc, vc):
    """A random Qwen3-VL of these configurations with its processor, saved by transformers."""
    import torch
    from transformers import PreTrainedTokenizerFast, Qwen3VLConfig, Qwen3VLForConditionalGeneration, Qwen3VLProcessor
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil
    from transformers.models.qwen3_vl.video_processing_qwen3_vl import Qwen3VLVideoProcessor
    sys.path.insert(0, os.path.join(ROOT, "scripts", "fixtures"))
    from make_qwen3vl_matrix import CHAT_TEMPLATE, END, IMAGE, START, TOKENIZER, VIDEO
    torch.manual_seed(0)
    config = Qwen3VLConfig(text_config=tc, vision_config=vc, image_token_id=IMAGE, video_token_id=VIDEO,
                           vision_start_token_id=START, vision_end_token_id=END,
                           tie_word_embeddings=tc.get("tie_word_embeddings", False))
    Qwen3VLForConditionalGeneration(config).save_pretrained(model_dir)
    tokenizer = PreTrainedTokenizerFast(tokenizer_file=TOKENIZER, eos_token="<|im_end|>", pad_token="<|endoftext|>")
    p = vc["patch_size"]
    image_processor = Qwen2VLImageProcessorPil(
        patch_size=p, temporal_patch_size=2, merge_size=2, image_mean=[0.5] * 3, image_std=[0.5] * 3,
        size={"shortest_edge": 1024, "longest_edge": 16777216})
    video_processor = Qwen3VLVideoProcessor(patch_size=p, temporal_patch_size=2, merge_size=2)
    Qwen3VLProcessor(image_processor=image_processor, tokenizer=tokenizer, video_processor=video_processor,
                     chat_template=CHAT_TEMPLATE).save_pretrained(model_dir)


def build(out, shape, images, size):
    """A random checkpoint of `shape` in `out`/model (kept when there), `images` frames and a vti
    record with them (twice)."""
    import numpy as np
    from PIL import Image
    sys.path.insert(0, os.path.join(ROOT, "scripts", "fixtures"))
    from make_qwen3vl_matrix import keyframe
    model_dir = os.path.join(out, "model")
    tc, vc = SHAPES[shape]
    if not os.path.isfile(os.path.join(model_dir, "preprocessor_config.json")):
        checkpoint(model_dir, tc, vc)
    rng = np.random.default_rng(0)
    keyframes = []
    for i in range(images):
        frame, _ = keyframe(rng, size, size, i)
        path = os.path.join(out, f"frame{i}.png")
        Image.fromarray(frame).save(path)
        keyframes.append({"step": i, "image": path, "overlay": path} | ({"event": i - 1} if i else {}))
    events = [{"kind": "forward", "count": 1, "start_step": i, "end_step": i, "forward_m": 0.25, "turn_deg": 0.0,
               "text": ACTIONS[i % len(ACTIONS)]} for i in range(images - 1)]
    record = {"vti": 2, "id": f"bench-{shape}", "keyframes": keyframes, "events": events}
    with open(os.path.join(out, "prompt.txt"), "w") as f:
        f.write(PROMPT + "\n")
    with open(os.path.join(out, "record.jsonl"), "w") as f:
        f.write(json.dumps(record) + "\n" + json.dumps(dict(record, id=record["id"] + "-again")) + "\n")


def transformers_side(out, new_tokens, threads):
    """Runs in its own process: prints one JSON line of timings and the greedy tokens' text."""
    import torch
    from PIL import Image
    from transformers import Qwen3VLForConditionalGeneration, Qwen3VLProcessor
    torch.set_num_threads(threads)
    t0 = time.time()
    model_dir = os.path.join(out, "model")
    model = Qwen3VLForConditionalGeneration.from_pretrained(model_dir, dtype=torch.float32).eval()
    model.set_attn_implementation("sdpa")
    model.generation_config.eos_token_id = None
    model.generation_config.pad_token_id = 0
    processor = Qwen3VLProcessor.from_pretrained(model_dir)
    record = json.loads(open(os.path.join(out, "record.jsonl")).readline())
    content = [{"type": "text", "text": open(os.path.join(out, "prompt.txt")).read().rstrip()}]
    frames = []
    for i, kf in enumerate(record["keyframes"]):
        if i > 0:
            content.append({"type": "text", "text": f"[Action {i}: {record['events'][kf['event']]['text']}]"})
        content.append({"type": "image"})
        frames.append(Image.open(kf["overlay"]).convert("RGB"))
    loaded = time.time()

    def inputs():
        x = processor.apply_chat_template([{"role": "user", "content": content}], images=frames,
                                          add_generation_prompt=True, tokenize=True, return_dict=True,
                                          return_tensors="pt")
        return {k: v for k, v in x.items() if k in ("input_ids", "attention_mask", "pixel_values",
                                                     "image_grid_thw", "mm_token_type_ids")}
    with torch.no_grad():
        # The first call pays one-off costs (kernel selection, allocation): the second counts.
        for _ in range(2):
            t1 = time.time()
            x = inputs()
            model.model.rope_deltas = None
            model.generate(**x, max_new_tokens=1, do_sample=False)
            prefill = time.time() - t1
        t2 = time.time()
        x = inputs()
        model.model.rope_deltas = None
        seq = model.generate(**x, max_new_tokens=new_tokens + 1, min_new_tokens=new_tokens + 1, do_sample=False)
        whole = time.time() - t2
    new = seq[0, x["input_ids"].shape[1]:]
    text = " ".join(processor.tokenizer.decode(new, skip_special_tokens=True).split())
    print(json.dumps({"prompt_tokens": int(x["input_ids"].shape[1]), "load_s": loaded - t0, "prefill_s": prefill,
                      "decode_tps": new_tokens / max(whole - prefill, 1e-9), "text": text}))


# Each side runs from a small launcher process, started before this one imports torch: Linux
# carries a parent's resident memory at the time of the fork into its child's peak (through
# fork and exec alike), so children of this process would all "peak" at its own size.
LAUNCHER = """
import json, os, subprocess, sys, time
for line in sys.stdin:
    job = json.loads(line)
    with open(job["out"], "wb") as out, open(job["err"], "wb") as err:
        t0 = time.time()
        p = subprocess.Popen(job["cmd"], stdout=out, stderr=err, env=job["env"])
        _, status, usage = os.wait4(p.pid, 0)
    print(json.dumps({"rc": os.waitstatus_to_exitcode(status), "seconds": time.time() - t0,
                      "peak_mib": usage.ru_maxrss / 1024}), flush=True)
"""
launcher = None


def run_side(cmd, env):
    """Runs `cmd` in a process of its own: its stdout, stderr, wall seconds and peak resident
    memory in MiB (from wait4 on its pid, so that it is this child's alone)."""
    with tempfile.TemporaryDirectory() as tmp:
        out, err = os.path.join(tmp, "out"), os.path.join(tmp, "err")
        launcher.stdin.write(json.dumps({"cmd": cmd, "env": env, "out": out, "err": err}) + "\n")
        launcher.stdin.flush()
        done = json.loads(launcher.stdout.readline())
        text, said = open(out).read(), open(err).read()
    if done["rc"] != 0:
        sys.exit(f"bench: {' '.join(cmd)} failed:\n{said[-2000:]}")
    return text, said, done["seconds"], done["peak_mib"]


def batch_side(vti, out, a, env):
    """`a.batch` records of 1 to `a.images` frames, described by vti one at a time and in one
    batch: the two commands' seconds (loading the model excluded: it is timed alone and taken
    off), the new tokens, and whether the texts are the same."""
    record = json.loads(open(os.path.join(out, "record.jsonl")).readline())
    with open(os.path.join(out, "batch.jsonl"), "w") as f:
        for i in range(a.batch):
            n = 1 + i % len(record["keyframes"])
            f.write(json.dumps(dict(record, id=f"b{i}", keyframes=record["keyframes"][:n])) + "\n")
    base = [vti, "--threads", str(a.threads), "--workdir", out, "describe", "--speaker", "vlm", "--model",
            os.path.join(out, "model"), "--dtype", "f32", "--prompt-file", os.path.join(out, "prompt.txt"),
            "--max-new-tokens", str(a.new_tokens), "--min-new-tokens", str(a.new_tokens)]
    # Loading alone: the model with no records to describe.
    empty = os.path.join(out, "empty.jsonl")
    open(empty, "w").close()
    _, _, load_s, _ = run_side(base + [empty], env)
    texts, seconds = [], []
    for size in (1, a.batch):
        text, _, s, _ = run_side(base + ["--batch-size", str(size), os.path.join(out, "batch.jsonl")], env)
        texts.append(text)
        seconds.append(max(s - load_s, 1e-9))
    return seconds[0], seconds[1], a.batch * a.new_tokens, texts[0] == texts[1]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--shapes", default="tiny,408m")
    ap.add_argument("--new-tokens", type=int, default=32)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument("--images", type=int, default=3)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--batch", type=int, default=8, help="records for vti's batched run (1: none)")
    ap.add_argument("--vti")
    ap.add_argument("--keep", help="folder for the checkpoints; reused when it has them")
    ap.add_argument("--transformers-side", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.transformers_side:
        transformers_side(a.transformers_side, a.new_tokens, a.threads)
        return
    global launcher
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                text=True)
    vti = a.vti
    if not vti:
        subprocess.run(["cargo", "build", "--release", "--quiet"], cwd=ROOT, check=True)
        vti = os.path.join(ROOT, "target/release/vti")
    vti = os.path.abspath(vti)
    work = a.keep or tempfile.mkdtemp(prefix="vti-bench-vlm-")
    env = dict(os.environ, OMP_NUM_THREADS=str(a.threads), RAYON_NUM_THREADS=str(a.threads),
               MKL_NUM_THREADS=str(a.threads))
    rows, batched = [], []
    for shape in a.shapes.split(","):
        out = os.path.join(work, shape)
        os.makedirs(out, exist_ok=True)
        build(out, shape, a.images, a.size)
        hf = [sys.executable, os.path.abspath(__file__), "--transformers-side", out,
              "--new-tokens", str(a.new_tokens), "--threads", str(a.threads)]
        text, _, hf_s, hf_peak = run_side(hf, env)
        theirs = json.loads(text.strip().splitlines()[-1])
        cmd = [vti, "--threads", str(a.threads), "--workdir", out, "describe", "--speaker", "vlm", "--model", os.path.join(out, "model"),
               "--dtype", "f32", "--prompt-file", os.path.join(out, "prompt.txt"), "--timings",
               "--max-new-tokens", str(a.new_tokens + 1), "--min-new-tokens", str(a.new_tokens + 1),
               os.path.join(out, "record.jsonl")]
        text, err, vti_s, vti_peak = run_side(cmd, env)
        said = re.findall(r"prefill (\d+) tokens in ([\d.]+) s .* decode (\d+) tokens in ([\d.]+) s", err)
        if len(said) != 2:
            sys.exit(f"bench: vti said no timings:\n{err[-2000:]}")
        m = said[1]
        ours = {"prompt_tokens": int(m[0]), "prefill_s": float(m[1]), "decode_tps": int(m[2]) / float(m[3]),
                "text": " ".join(text.strip().splitlines()[-1].split())}
        rows.append((shape, theirs, ours, hf_s, vti_s, (hf_peak, vti_peak)))
        same = "same" if theirs["text"] == ours["text"] else "DIFFERENT"
        print(f"{shape}: {ours['prompt_tokens']} prompt tokens; greedy texts {same}", file=sys.stderr)
        if same != "same":
            print(f"  transformers: {theirs['text']}\n  vti:          {ours['text']}", file=sys.stderr)
        if a.batch > 1:
            batched.append((shape,) + batch_side(vti, out, a, env))
    print(f"\n{a.threads} threads, f32, {a.images} images of {a.size}x{a.size}, {a.new_tokens} new tokens\n"
          "| shape | side | prefill s | decode tokens/s | command s | peak MiB |\n|---|---|---|---|---|---|")
    for shape, theirs, ours, hf_s, vti_s, (hp, vp) in rows:
        print(f"| {shape} | transformers | {theirs['prefill_s']:.3f} | {theirs['decode_tps']:.1f} | {hf_s:.1f} | {hp:.0f} |")
        print(f"| {shape} | vti | {ours['prefill_s']:.3f} | {ours['decode_tps']:.1f} | {vti_s:.1f} | {vp:.0f} |")
        print(f"| {shape} | vti / transformers | {theirs['prefill_s'] / ours['prefill_s']:.2f}x faster | "
              f"{ours['decode_tps'] / theirs['decode_tps']:.2f}x | {hf_s / vti_s:.2f}x faster | |")
    if batched:
        print(f"\nvti alone: {a.batch} records (1 to {a.images} images each), {a.new_tokens} new tokens each, one "
              "at a time and all together (--batch-size)\n"
              "| shape | one at a time s | together s | new tokens/s one at a time | together | same texts |\n"
              "|---|---|---|---|---|---|")
        for shape, one_s, all_s, tokens, same in batched:
            print(f"| {shape} | {one_s:.1f} | {all_s:.1f} | {tokens / one_s:.1f} | {tokens / all_s:.1f} | "
                  f"{'yes' if same else 'NO'} |")


if __name__ == "__main__":
    main()
