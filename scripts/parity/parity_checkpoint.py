"""A checkpoint written by `vti train sft`, loaded by transformers: greedy instructions for records,
to compare with `vti describe --speaker vlm` on the same records.

Loads the folder with Qwen3VLForConditionalGeneration and Qwen3VLProcessor (f32, eager), and
VTMod's vp_encoder.pt and vp_adapters.pt with torch.load(weights_only=True) into a module built
to the authors' spec, hooked after its block. Builds vti's prompt layout (the prompt, frame 0,
then `[Action i: event text]` and frame i) through the processor's chat template, and prints one
instruction per record. With --vti it also runs vti and says whether every text is equal.

Usage: /tmp/tv/bin/python scripts/parity/parity_checkpoint.py CHECKPOINT RECORDS.jsonl
       --workdir DIR [--prompt-file FILE] [--no-action-text] [--vti PATH] [--max-new-tokens N]
Needs torch and transformers 5 (not installed by setup; see scripts/README.md).
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np
import torch
from PIL import Image
from transformers import Qwen3VLForConditionalGeneration, Qwen3VLProcessor

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "fixtures"))
from make_qwen3vl_matrix import VPEncoder, VPSpatialAdapter  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("checkpoint")
    ap.add_argument("records")
    ap.add_argument("--workdir", required=True)
    ap.add_argument("--prompt-file")
    ap.add_argument("--no-action-text", action="store_true")
    ap.add_argument("--max-new-tokens", type=int, default=150)
    ap.add_argument("--vti")
    a = ap.parse_args()
    model = Qwen3VLForConditionalGeneration.from_pretrained(a.checkpoint, dtype=torch.float32).eval()
    model.set_attn_implementation("eager")
    processor = Qwen3VLProcessor.from_pretrained(a.checkpoint)
    hook = None
    if os.path.isfile(os.path.join(a.checkpoint, "vp_encoder.pt")):
        encoder = VPEncoder()
        encoder.load_state_dict(torch.load(os.path.join(a.checkpoint, "vp_encoder.pt"), weights_only=True))
        state = torch.load(os.path.join(a.checkpoint, "vp_adapters.pt"), weights_only=True)
        block = int(next(iter(state)).split(".")[0])
        adapters = torch.nn.ModuleDict({str(block): VPSpatialAdapter(model.config.vision_config.hidden_size)})
        adapters.load_state_dict(state)
        hook = (encoder, adapters[str(block)], block)
    prompt = open(a.prompt_file).read().rstrip() if a.prompt_file else None
    if prompt is None:
        sys.exit("give --prompt-file (vti's own prompts live in src/speaker/vlm.rs)")
    stop = [processor.tokenizer.convert_tokens_to_ids(t) for t in ["<|im_end|>", "<|endoftext|>"]]
    texts = []
    for line in open(a.records):
        r = json.loads(line)
        events = r.get("events") or []
        frames, masks, content = [], [], [{"type": "text", "text": prompt}]
        for i, kf in enumerate(r["keyframes"]):
            if i > 0 and not a.no_action_text:
                e = kf.get("event")
                content.append({"type": "text", "text": f"[Action {i}: {events[e]['text'] if e is not None else ''}]"})
            content.append({"type": "image"})
            path = lambda p: p if os.path.isabs(p) else os.path.join(a.workdir, p)
            frames.append(Image.open(path(kf["overlay"])).convert("RGB"))
            m = np.array(Image.open(path(kf["mask"])).convert("RGB")) if kf.get("mask") else None
            masks.append(torch.from_numpy(m).permute(2, 0, 1).gt(127).float() if m is not None
                         else torch.zeros(3, frames[-1].height, frames[-1].width))
        inputs = processor.apply_chat_template([{"role": "user", "content": content}], images=frames,
                                               add_generation_prompt=True, tokenize=True, return_dict=True,
                                               return_tensors="pt")
        handles = []
        if hook is not None:
            encoder, adapter, block = hook
            with torch.no_grad():
                vp = encoder(masks, inputs["image_grid_thw"].tolist())
            handles.append(model.model.visual.blocks[block].register_forward_hook(lambda m, x, o: adapter(o, vp)))
        with torch.no_grad():
            model.model.rope_deltas = None
            out = model.generate(**inputs, max_new_tokens=a.max_new_tokens, do_sample=False, eos_token_id=stop)
        for h in handles:
            h.remove()
        new = out[0, inputs["input_ids"].shape[1]:]
        texts.append(" ".join(processor.tokenizer.decode(new, skip_special_tokens=True).split()))
        print(texts[-1])
    if a.vti:
        cmd = [a.vti, "--workdir", a.workdir, "describe", "--speaker", "vlm", "--model", a.checkpoint,
               "--max-new-tokens", str(a.max_new_tokens), a.records]
        cmd += ["--prompt-file", a.prompt_file] if a.prompt_file else []
        cmd += ["--no-action-text"] if a.no_action_text else []
        theirs = subprocess.run(cmd, stdout=subprocess.PIPE, check=True).stdout.decode().splitlines()
        same = theirs == texts
        print(f"vti and transformers agree on {sum(x == y for x, y in zip(theirs, texts))} of {len(texts)}",
              file=sys.stderr)
        sys.exit(0 if same else 1)


if __name__ == "__main__":
    main()
