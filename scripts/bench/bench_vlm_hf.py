"""vti's instruction model against transformers, side by side, on the same random Hub-layout
checkpoints, the same prompt and the same images: prefill seconds (vision tower, prompt and the
first token), decode tokens per second, the whole command's seconds and its peak resident memory,
and whether the greedy tokens agree.

Shapes (random weights, transformers' own initialisation, saved with `save_pretrained`):
  tiny  the test fixtures' size (text 64 wide, 3 layers; vision 4 blocks of 32)
  408m  text 2048 wide, 4 layers, 16 heads on 8 KV heads, MLP 6144; vision 8 blocks of 1024
        (three DeepStack taps): 408M parameters, the shapes issue 15 was measured on
  2b    Qwen3-VL-2B's widths with 8 of its 28 text layers and 8 of its 24 vision blocks
  8b    Qwen3-VL-8B whole (36 text layers, 27 vision blocks, its vocabulary), in bf16: for a GPU
        (`--device cuda --dtype bf16 --images 32 --size 768x384`, as the GPU bundle's check.sh runs it)

Each side runs in a process of its own, in `--dtype` on `--device`, with the same number of CPU
threads, and describes the record `--repeat` + 1 times: the first answer pays one-off costs and
is not counted, the table gives the medians of the others; the command's seconds and peak memory
are the whole process's. The two sides take turns for `--rounds` rounds (this machine's speed
drifts by a quarter within minutes); the table gives the medians over the rounds, and the median
of the ratios within a round. transformers (sdpa attention): prefill is
`generate(max_new_tokens=1)` (image processing included), decoding the rest of
`generate(max_new_tokens=N+1)` after it. vti: `vti describe --speaker vlm --timings`, which says
both. Stop tokens are ignored so that both decode N tokens.

Then vti alone describes `--batch` records (1 to `--images` frames each) one at a time and
all together (`--batch-size`): seconds, new tokens per second, and whether the texts agree.

Usage: /tmp/tv/bin/python scripts/bench/bench_vlm_hf.py [--shapes tiny,408m] [--new-tokens 32]
       [--threads 2] [--images 3] [--size 256|WxH] [--device cpu|cuda] [--dtype f32|bf16]
       [--repeat 3] [--rounds 3] [--batch 8] [--vti PATH] [--keep DIR]
Needs torch and transformers 5 (see scripts/README.md). Builds the release binary unless --vti.
"""

import argparse
import json
import os
import re
import statistics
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
    "8b": (text_config(hidden_size=4096, intermediate_size=12288, num_attention_heads=32, num_key_value_heads=8,
                       head_dim=128, num_hidden_layers=36, rope_parameters=QWEN_ROPE, vocab_size=151936,
                       max_position_embeddings=262144),
           vision_config(hidden_size=1152, intermediate_size=4304, num_heads=16, depth=27,
                         deepstack_visual_indexes=[8, 16, 24], num_position_embeddings=2304,
                         out_hidden_size=4096)),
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
    # The 8B's random weights are drawn on the GPU when there is one (minutes on a CPU) and kept
    # in bf16, as it is released.
    big = tc["num_hidden_layers"] > 8
    with torch.device("cuda" if big and torch.cuda.is_available() else "cpu"):
        model = Qwen3VLForConditionalGeneration(config)
    (model.to(torch.bfloat16) if big else model).save_pretrained(model_dir)
    del model
    tokenizer = PreTrainedTokenizerFast(tokenizer_file=TOKENIZER, eos_token="<|im_end|>", pad_token="<|endoftext|>")
    p = vc["patch_size"]
    image_processor = Qwen2VLImageProcessorPil(
        patch_size=p, temporal_patch_size=2, merge_size=2, image_mean=[0.5] * 3, image_std=[0.5] * 3,
        size={"shortest_edge": 1024, "longest_edge": 16777216})
    video_processor = Qwen3VLVideoProcessor(patch_size=p, temporal_patch_size=2, merge_size=2)
    Qwen3VLProcessor(image_processor=image_processor, tokenizer=tokenizer, video_processor=video_processor,
                     chat_template=CHAT_TEMPLATE).save_pretrained(model_dir)


def build(out, shape, images, width, height, copies):
    """A random checkpoint of `shape` in `out`/model (kept when there), `images` frames and a vti
    record with them (`copies` times)."""
    import numpy as np
    from PIL import Image
    sys.path.insert(0, os.path.join(ROOT, "scripts", "fixtures"))
    from make_qwen3vl_matrix import keyframe
    model_dir = os.path.join(out, "model")
    tc, vc = SHAPES[shape]
    if not os.path.isfile(os.path.join(model_dir, "tokenizer.json")):
        checkpoint(model_dir, tc, vc)
    rng = np.random.default_rng(0)
    keyframes = []
    for i in range(images):
        frame, _ = keyframe(rng, height, width, i)
        path = os.path.join(out, f"frame{i}.png")
        Image.fromarray(frame).save(path)
        keyframes.append({"step": i, "image": path, "overlay": path} | ({"event": i - 1} if i else {}))
    events = [{"kind": "forward", "count": 1, "start_step": i, "end_step": i, "forward_m": 0.25, "turn_deg": 0.0,
               "text": ACTIONS[i % len(ACTIONS)]} for i in range(images - 1)]
    record = {"vti": 2, "id": f"bench-{shape}", "keyframes": keyframes, "events": events}
    with open(os.path.join(out, "prompt.txt"), "w") as f:
        f.write(PROMPT + "\n")
    with open(os.path.join(out, "record.jsonl"), "w") as f:
        f.writelines(json.dumps(dict(record, id=f"{record['id']}-{i}")) + "\n" for i in range(copies))


def transformers_side(out, new_tokens, threads, device, dtype, repeat):
    """Runs in its own process: prints one JSON line of timings and the greedy tokens' text."""
    import torch
    from PIL import Image
    from transformers import Qwen3VLForConditionalGeneration, Qwen3VLProcessor
    torch.set_num_threads(threads)
    t0 = time.time()
    model_dir = os.path.join(out, "model")
    dtype = {"f32": torch.float32, "bf16": torch.bfloat16}[dtype]
    model = Qwen3VLForConditionalGeneration.from_pretrained(model_dir, dtype=dtype).to(device).eval()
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
        return {k: v.to(device) for k, v in x.items() if k in ("input_ids", "attention_mask", "pixel_values",
                                                                "image_grid_thw", "mm_token_type_ids")}

    def wait():
        if device == "cuda":
            torch.cuda.synchronize()
    prefills, rates = [], []
    with torch.no_grad():
        # The first answer pays one-off costs (kernel selection, allocation) and is not counted.
        for _ in range(repeat + 1):
            t1 = time.time()
            x = inputs()
            model.model.rope_deltas = None
            model.generate(**x, max_new_tokens=1, do_sample=False)
            wait()
            prefills.append(time.time() - t1)
            t2 = time.time()
            x = inputs()
            model.model.rope_deltas = None
            seq = model.generate(**x, max_new_tokens=new_tokens + 1, min_new_tokens=new_tokens + 1,
                                 do_sample=False)
            wait()
            rates.append(new_tokens / max(time.time() - t2 - prefills[-1], 1e-9))
    new = seq[0, x["input_ids"].shape[1]:]
    text = " ".join(processor.tokenizer.decode(new, skip_special_tokens=True).split())
    print(json.dumps({"prompt_tokens": int(x["input_ids"].shape[1]), "load_s": loaded - t0,
                      "prefill_s": statistics.median(prefills[1:]), "decode_tps": statistics.median(rates[1:]),
                      "text": text}))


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
            os.path.join(out, "model"), "--dtype", a.dtype, "--device", a.device, "--prompt-file",
            os.path.join(out, "prompt.txt"),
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
    ap.add_argument("--size", default="256", help="frame size, N or WxH")
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--dtype", default="f32", choices=["f32", "bf16"])
    ap.add_argument("--repeat", type=int, default=3, help="answers timed after the first (medians)")
    ap.add_argument("--rounds", type=int, default=3, help="runs of each side, taking turns")
    ap.add_argument("--batch", type=int, default=8, help="records for vti's batched run (1: none)")
    ap.add_argument("--vti")
    ap.add_argument("--keep", help="folder for the checkpoints; reused when it has them")
    ap.add_argument("--transformers-side", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.transformers_side:
        transformers_side(a.transformers_side, a.new_tokens, a.threads, a.device, a.dtype, a.repeat)
        return
    global launcher
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                text=True)
    width, height = (int(v) for v in (a.size.split("x") if "x" in a.size else (a.size, a.size)))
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
        build(out, shape, a.images, width, height, a.repeat + 1)
        hf = [sys.executable, os.path.abspath(__file__), "--transformers-side", out, "--new-tokens",
              str(a.new_tokens), "--threads", str(a.threads), "--device", a.device, "--dtype", a.dtype,
              "--repeat", str(a.repeat)]
        cmd = [vti, "--threads", str(a.threads), "--workdir", out, "describe", "--speaker", "vlm", "--model",
               os.path.join(out, "model"), "--dtype", a.dtype, "--device", a.device, "--prompt-file",
               os.path.join(out, "prompt.txt"), "--timings", "--max-new-tokens", str(a.new_tokens + 1),
               "--min-new-tokens", str(a.new_tokens + 1), os.path.join(out, "record.jsonl")]
        # The sides take turns, round after round, so that both see the machine's drifts alike.
        rounds = []
        for _ in range(a.rounds):
            text, _, hf_s, hf_peak = run_side(hf, env)
            theirs = json.loads(text.strip().splitlines()[-1]) | {"command_s": hf_s, "peak_mib": hf_peak}
            text, err, vti_s, vti_peak = run_side(cmd, env)
            said = re.findall(r"prefill (\d+) tokens in ([\d.]+) s .* decode (\d+) tokens in ([\d.]+) s", err)
            if len(said) != a.repeat + 1:
                sys.exit(f"bench: vti said no timings:\n{err[-2000:]}")
            ours = {"prompt_tokens": int(said[0][0]), "prefill_s": statistics.median(float(m[1]) for m in said[1:]),
                    "decode_tps": statistics.median(int(m[2]) / float(m[3]) for m in said[1:]),
                    "text": " ".join(text.strip().splitlines()[-1].split()), "command_s": vti_s,
                    "peak_mib": vti_peak}
            rounds.append((theirs, ours))
        rows.append((shape, rounds))
        theirs, ours = rounds[-1]

        same = "same" if theirs["text"] == ours["text"] else "DIFFERENT"
        print(f"{shape}: {ours['prompt_tokens']} prompt tokens; greedy texts {same}", file=sys.stderr)
        if same != "same":
            print(f"  transformers: {theirs['text']}\n  vti:          {ours['text']}", file=sys.stderr)
        if a.batch > 1:
            batched.append((shape,) + batch_side(vti, out, a, env))
    print(f"\n{a.device}, {a.threads} threads, {a.dtype}, {a.images} images of {width}x{height}, "
          f"{a.new_tokens} new tokens; medians of {a.rounds} rounds, and of the ratios within a round\n"
          "| shape | side | prefill s | decode tokens/s | command s | peak MiB |\n|---|---|---|---|---|---|")
    med = statistics.median
    for shape, rounds in rows:
        for side, name in ((0, "transformers"), (1, "vti")):
            r = [x[side] for x in rounds]
            print(f"| {shape} | {name} | {med(x['prefill_s'] for x in r):.3f} | {med(x['decode_tps'] for x in r):.1f} | "
                  f"{med(x['command_s'] for x in r):.1f} | {max(x['peak_mib'] for x in r):.0f} |")
        ratio = lambda f: med(f(t, o) for t, o in rounds)
        print(f"| {shape} | vti / transformers | {ratio(lambda t, o: t['prefill_s'] / o['prefill_s']):.2f}x faster | "
              f"{ratio(lambda t, o: o['decode_tps'] / t['decode_tps']):.2f}x | "
              f"{ratio(lambda t, o: t['command_s'] / o['command_s']):.2f}x faster | |")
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
