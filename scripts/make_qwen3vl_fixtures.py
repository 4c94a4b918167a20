#!/usr/bin/env python3
"""Writes the parity fixtures of vti's Qwen3-VL and VTMod: a tiny random
Qwen3VLForConditionalGeneration from `transformers` (f32, eager attention), laid out as a Hugging
Face checkpoint, with inputs and the reference's intermediate results.

Usage: scripts/make_qwen3vl_fixtures.py OUT_DIR [R2R_CE_DIR]
       (vti keeps them in tests/fixtures/qwen3vl; the R2R-CE train split's instructions, by
       default from ../shared/data/r2r-ce, train the tiny tokenizer)

Needs torch and transformers (>= 4.57.1), which CI does not: the fixtures are committed. Install
them in a virtual environment of their own, e.g. `python3 -m venv /tmp/tv && /tmp/tv/bin/pip
install torch transformers safetensors`.

OUT_DIR/model/       config.json (in the Hub's layout: rope_scaling and rope_theta in text_config,
                     as the released Qwen3-VL checkpoints have it), model.safetensors,
                     preprocessor_config.json (8-pixel patches, 1024 to 6000 pixels) and
                     tokenizer.json (a byte-level BPE of 1000 tokens trained on R2R-CE
                     instructions, then Qwen's special tokens at the ids of the config)
OUT_DIR/vtmod/       vp_encoder.pt and vp_adapters.pt (f32 state dicts; the authors save bf16,
                     vp_encoder.bf16.pt is that too), built to the spec of the authors' VTMod
OUT_DIR/cases.safetensors
    for each case C in single, multi:
      C.input_ids [L] (i64), C.pixel_values [P, 3*2*8*8], C.grid_thw [N, 3] (i64),
      C.vision.embed [P, 32]      patch embedding plus interpolated position embedding
      C.vision.merged [M, 64]     the merger's output, the image tokens' embeddings
      C.vision.deepstack.K [M, 64]
      C.position_ids [3, L] (i64), C.rope_delta [1] (i64)
      C.logits [L, vocab]
      C.generated [G] (i64)       greedy continuation, G = 12 tokens, no early stop
    and for multi with the VTP masks through VTMod (the reference token order):
      vtmod.masks.I [3, H, W]     one per image, 0 or 1
      vtmod.features [P, 384]     the encoder's pooled, raster-flattened features
      vtmod.vision.merged, vtmod.vision.deepstack.K, vtmod.logits, vtmod.generated
    multi.image.I [H, W, 3] (u8)  the images before processing
    resize.image [75, 100, 3] (u8), resize.pixel_values, resize.grid_thw: an image that
                                  transformers' own (PIL) processor resizes to 64x80
    text.N (i64)                  the tokenizer's ids of sentence N of tokenizer_cases.json
"""

import json
import os
import sys

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from safetensors.torch import save_file
from transformers import Qwen3VLConfig, Qwen3VLForConditionalGeneration

IMAGE, VIDEO, START, END, EOS = 1000, 1001, 1002, 1003, 1004
PATCH, TEMPORAL, MERGE = 8, 2, 2
VTMOD_LAYER = 1  # the authors hook after 0-based block 7 of 27; the tiny tower has 4 blocks
GENERATED = 12

HUB_CONFIG = {
    "architectures": ["Qwen3VLForConditionalGeneration"],
    "model_type": "qwen3_vl",
    "image_token_id": IMAGE,
    "video_token_id": VIDEO,
    "vision_start_token_id": START,
    "vision_end_token_id": END,
    "tie_word_embeddings": False,
    "text_config": {
        "model_type": "qwen3_vl_text",
        "attention_bias": False,
        "attention_dropout": 0.0,
        "bos_token_id": 1005,
        "eos_token_id": EOS,
        "head_dim": 16,
        "hidden_act": "silu",
        "hidden_size": 64,
        "initializer_range": 0.02,
        "intermediate_size": 96,
        "max_position_embeddings": 4096,
        "num_attention_heads": 4,
        "num_hidden_layers": 3,
        "num_key_value_heads": 2,
        "rms_norm_eps": 1e-6,
        "rope_scaling": {"mrope_interleaved": True, "mrope_section": [4, 2, 2], "rope_type": "default"},
        "rope_theta": 5000000,
        "use_cache": True,
        "vocab_size": 1024,
    },
    "vision_config": {
        "model_type": "qwen3_vl",
        "deepstack_visual_indexes": [1, 2],
        "depth": 4,
        "hidden_act": "gelu_pytorch_tanh",
        "hidden_size": 32,
        "in_channels": 3,
        "initializer_range": 0.02,
        "intermediate_size": 48,
        "num_heads": 2,
        "num_position_embeddings": 16,
        "out_hidden_size": 64,
        "patch_size": PATCH,
        "spatial_merge_size": MERGE,
        "temporal_patch_size": TEMPORAL,
    },
}


def patchify(image):
    """Qwen2-VL's image processor after resizing and normalisation: a still image (3, H, W) is
    repeated to fill the temporal patch, and patches are laid out in 2x2 merge-window order."""
    c, h, w = image.shape
    frames = image[None].repeat(TEMPORAL, 0)  # (T, C, H, W)
    gh, gw = h // PATCH, w // PATCH
    x = frames.reshape(1, TEMPORAL, c, gh // MERGE, MERGE, PATCH, gw // MERGE, MERGE, PATCH)
    x = x.transpose(0, 3, 6, 4, 7, 2, 1, 5, 8)
    return x.reshape(gh * gw, c * TEMPORAL * PATCH * PATCH), [1, gh, gw]


def normalise(rgb):
    mean = np.array([0.5, 0.5, 0.5], dtype=np.float32)[:, None, None]
    std = np.array([0.5, 0.5, 0.5], dtype=np.float32)[:, None, None]
    return (rgb.astype(np.float32).transpose(2, 0, 1) / 255.0 - mean) / std


class VPEncoder(nn.Module):
    """The VTP encoder as the authors' reference describes it."""

    def __init__(self):
        super().__init__()
        dims, layers, c = (64, 128, 256), [], 3
        for d in dims:
            layers += [nn.Conv2d(c, d, 3, stride=2, padding=1), nn.GroupNorm(min(8, d), d), nn.GELU()]
            c = d
        layers.append(nn.Conv2d(c, 384, 1))
        self.features = nn.Sequential(*layers)

    def forward(self, masks, grids):
        out = []
        for m, (t, h, w) in zip(masks, grids):
            f = F.adaptive_avg_pool2d(self.features(m[None]), (h, w))[0]
            out.append(f.flatten(1).transpose(0, 1).repeat(t, 1))
        return torch.cat(out)


class VPSpatialAdapter(nn.Module):
    def __init__(self, hidden):
        super().__init__()
        self.vp_proj = nn.Linear(384, hidden)
        self.norm_vp = nn.LayerNorm(hidden, eps=1e-5)
        self.gate = nn.Parameter(torch.full((hidden,), 0.002))

    def forward(self, h, v):
        return h + self.gate * self.norm_vp(self.vp_proj(v))


def vision_forward(visual, pixel_values, grid_thw, adapter=None, vp=None):
    """The reference vision forward (as transformers runs it), with the authors' VTMod injection
    after block VTMOD_LAYER when `adapter` is given; also returns the embedding before the blocks."""
    captured = {}
    hooks = [visual.blocks[0].register_forward_pre_hook(lambda m, a: captured.setdefault("embed", a[0].clone()))]
    if adapter is not None:
        hooks.append(visual.blocks[VTMOD_LAYER].register_forward_hook(lambda m, a, out: adapter(out, vp)))
    out = visual(pixel_values, grid_thw=grid_thw, return_dict=True)
    for h in hooks:
        h.remove()
    return captured["embed"], out.pooler_output, out.deepstack_features


def run_case(model, prefix, pieces, images, tensors, adapter=None, vp=None):
    ids, pixels, grids = [], [], []
    image_iter = iter(images)
    for piece in pieces:
        if piece == "image":
            pv, grid = patchify(normalise(next(image_iter)))
            pixels.append(pv)
            grids.append(grid)
            ids += [START] + [IMAGE] * (grid[1] * grid[2] // MERGE**2) + [END]
        else:
            ids += piece
    input_ids = torch.tensor([ids])
    pixel_values = torch.from_numpy(np.concatenate(pixels))
    grid_thw = torch.tensor(grids)
    mm = (input_ids == IMAGE).int()
    with torch.no_grad():
        embed, merged, deepstack = vision_forward(model.model.visual, pixel_values, grid_thw, adapter, vp)
        hooks = []
        if adapter is not None:
            hooks.append(
                model.model.visual.blocks[VTMOD_LAYER].register_forward_hook(lambda m, a, out: adapter(out, vp))
            )
        position_ids, delta = model.model.get_rope_index(input_ids, mm, image_grid_thw=grid_thw)
        model.model.rope_deltas = None
        logits = model(
            input_ids=input_ids, pixel_values=pixel_values, image_grid_thw=grid_thw, mm_token_type_ids=mm
        ).logits[0]
        model.model.rope_deltas = None
        gen = model.generate(
            input_ids=input_ids,
            pixel_values=pixel_values,
            image_grid_thw=grid_thw,
            mm_token_type_ids=mm,
            max_new_tokens=GENERATED,
            min_new_tokens=GENERATED,
            do_sample=False,
        )[0, len(ids):]
        for h in hooks:
            h.remove()
    if adapter is None:
        tensors[f"{prefix}.input_ids"] = input_ids[0]
        tensors[f"{prefix}.pixel_values"] = pixel_values
        tensors[f"{prefix}.grid_thw"] = grid_thw
        tensors[f"{prefix}.vision.embed"] = embed
        tensors[f"{prefix}.position_ids"] = position_ids[:, 0]
        tensors[f"{prefix}.rope_delta"] = delta[0]
    tensors[f"{prefix}.vision.merged"] = merged
    for k, d in enumerate(deepstack):
        tensors[f"{prefix}.vision.deepstack.{k}"] = d
    tensors[f"{prefix}.logits"] = logits
    tensors[f"{prefix}.generated"] = gen
    return grids


SPECIAL = ["<|image_pad|>", "<|video_pad|>", "<|vision_start|>", "<|vision_end|>", "<|im_end|>", "<|im_start|>", "<|endoftext|>"]
SENTENCES = [
    "Walk past the sofa and stop at the top of the stairs.",
    "<|im_start|>user\nDescribe the route.<|vision_start|><|image_pad|><|image_pad|><|vision_end|>[Action 1: turn left for 30 degrees]<|im_end|>\n<|im_start|>assistant\n",
    "  Exit   the bedroom,\tturn RIGHT; wait by the 2nd door (near the plant)!  ",
    "Gehe geradeaus über den Flur — und warte dort. 走到门口",
]


def write_tokenizer(out, tensors):
    """A byte-level BPE with Qwen2's pre-tokenizer pattern, trained on R2R-CE instructions, and
    Qwen's special tokens after its 1000 tokens (so <|image_pad|> is 1000, as in the config)."""
    import gzip

    from tokenizers import Regex, Tokenizer, decoders, models, pre_tokenizers, trainers

    data = sys.argv[2] if len(sys.argv) > 2 else os.path.join(os.path.dirname(__file__), "../../shared/data/r2r-ce")
    episodes = json.load(gzip.open(os.path.join(data, "train.json.gz")))["episodes"]
    corpus = [e["instruction"]["instruction_text"] for e in episodes[:3000]]
    qwen_split = (
        r"(?i:'s|'t|'re|'ve|'m|'ll|'d)|[^\r\n\p{L}\p{N}]?\p{L}+|\p{N}| ?[^\s\p{L}\p{N}]+[\r\n]*|\s*[\r\n]+|\s+(?!\S)|\s+"
    )
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [
            pre_tokenizers.Split(Regex(qwen_split), behavior="isolated", invert=False),
            pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False),
        ]
    )
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=1000, initial_alphabet=pre_tokenizers.ByteLevel.alphabet(), show_progress=False
    )
    tok.train_from_iterator(corpus, trainer)
    assert tok.get_vocab_size() == 1000, tok.get_vocab_size()
    tok.add_special_tokens(SPECIAL)
    assert tok.token_to_id("<|image_pad|>") == IMAGE and tok.token_to_id("<|im_end|>") == EOS
    tok.save(f"{out}/model/tokenizer.json")
    with open(f"{out}/tokenizer_cases.json", "w") as f:
        json.dump(SENTENCES, f, indent=1, ensure_ascii=False)
    for i, s in enumerate(SENTENCES):
        tensors[f"text.{i}"] = torch.tensor(tok.encode(s).ids, dtype=torch.int64)


def main():
    out = sys.argv[1]
    os.makedirs(f"{out}/model", exist_ok=True)
    os.makedirs(f"{out}/vtmod", exist_ok=True)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    config = Qwen3VLConfig(**json.loads(json.dumps(HUB_CONFIG)))
    model = Qwen3VLForConditionalGeneration(config).eval()
    model.config._attn_implementation = "eager"
    model.model.visual.config._attn_implementation = "eager"
    model.model.language_model.config._attn_implementation = "eager"
    model.generation_config.eos_token_id = None
    model.generation_config.pad_token_id = 0
    # Random weights large enough that every part shows in the outputs.
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("norm.weight") or "norm1" in name or "norm2" in name or "_norm" in name:
                p.copy_(1.0 + 0.1 * torch.randn_like(p))
            else:
                p.copy_(0.08 * torch.randn_like(p))
    state = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(state, f"{out}/model/model.safetensors", metadata={"format": "pt"})
    with open(f"{out}/model/config.json", "w") as f:
        json.dump(HUB_CONFIG, f, indent=2)

    text = lambda n: [int(t) for t in rng.integers(0, 999, n)]
    tensors = {}
    single = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)]
    run_case(model, "single", [text(5), "image", text(7)], single, tensors)
    multi = [rng.integers(0, 256, s, dtype=np.uint8) for s in [(48, 64, 3), (64, 48, 3), (32, 32, 3)]]
    pieces = [text(4), "image", text(3), "image", text(2), "image", text(6)]
    grids = run_case(model, "multi", pieces, multi, tensors)

    torch.manual_seed(1)
    encoder = VPEncoder().eval()
    adapters = nn.ModuleDict({str(VTMOD_LAYER): VPSpatialAdapter(HUB_CONFIG["vision_config"]["hidden_size"])})
    with torch.no_grad():
        adapters[str(VTMOD_LAYER)].gate.copy_(0.5 * torch.randn(HUB_CONFIG["vision_config"]["hidden_size"]))
        adapters[str(VTMOD_LAYER)].norm_vp.weight.copy_(1.0 + 0.1 * torch.randn(HUB_CONFIG["vision_config"]["hidden_size"]))
        masks = []
        for i, img in enumerate(multi):
            m = torch.zeros(3, img.shape[0], img.shape[1])
            m[0, img.shape[0] // 2 :, img.shape[1] // 3 : img.shape[1] // 2] = 1  # a ribbon
            m[1, 5:12, 4:30] = float(i == 1)  # an arrow on the second image
            m[2, 2:10, -12:-2] = float(i == 2)  # a marker on the third
            masks.append(m)
            tensors[f"vtmod.masks.{i}"] = m
        vp = encoder(masks, grids)
        tensors["vtmod.features"] = vp
    run_case(model, "vtmod", pieces, multi, tensors, adapters[str(VTMOD_LAYER)], vp)
    torch.save({k: v.clone() for k, v in encoder.state_dict().items()}, f"{out}/vtmod/vp_encoder.pt")
    torch.save({k: v.clone() for k, v in adapters.state_dict().items()}, f"{out}/vtmod/vp_adapters.pt")
    torch.save({k: v.to(torch.bfloat16).clone() for k, v in encoder.state_dict().items()}, f"{out}/vtmod/vp_encoder.bf16.pt")

    for i, img in enumerate(multi):
        tensors[f"multi.image.{i}"] = torch.from_numpy(img)
    preprocessor = {
        "patch_size": PATCH,
        "temporal_patch_size": TEMPORAL,
        "merge_size": MERGE,
        "size": {"shortest_edge": 1024, "longest_edge": 6000},
        "image_mean": [0.5, 0.5, 0.5],
        "image_std": [0.5, 0.5, 0.5],
        "image_processor_type": "Qwen2VLImageProcessor",
    }
    with open(f"{out}/model/preprocessor_config.json", "w") as f:
        json.dump(preprocessor, f, indent=2)
    from transformers.models.qwen2_vl.image_processing_pil_qwen2_vl import Qwen2VLImageProcessorPil

    proc = Qwen2VLImageProcessorPil(
        patch_size=PATCH, temporal_patch_size=TEMPORAL, merge_size=MERGE,
        size=preprocessor["size"], image_mean=[0.5] * 3, image_std=[0.5] * 3,
    )
    big = rng.integers(0, 256, (75, 100, 3), dtype=np.uint8)
    big[20:50, 30:70] = [250, 30, 30]  # a block with sharp edges, so resampling shows
    from PIL import Image as PILImage

    r = proc(images=[PILImage.fromarray(big)], return_tensors="pt")
    tensors["resize.image"] = torch.from_numpy(big)
    tensors["resize.pixel_values"] = r["pixel_values"].float()
    tensors["resize.grid_thw"] = r["image_grid_thw"]
    write_tokenizer(out, tensors)

    save_file({k: v.contiguous() for k, v in tensors.items()}, f"{out}/cases.safetensors")
    for k, v in sorted(tensors.items()):
        print(f"{k:28s} {tuple(v.shape)} {v.dtype}", file=sys.stderr)


if __name__ == "__main__":
    main()
