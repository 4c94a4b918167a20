#!/usr/bin/env python3
"""Throughput and latency of `vti serve` with batching on (--max-batch 8) and off (--max-batch 1).

Assembles the tiny random checkpoint of tests/fixtures/qwen3vl (with VTMod) in a temporary
folder, starts `vti serve` on a free port, and runs N concurrent clients (threads, http.client)
for a bounded time each, every request carrying two PNG frames and their masks. While the load
runs, a side thread sends malformed and oversized requests and checks that each gets a 4xx and
that the server stays up. Prints a Markdown table. Python's standard library only.

With --width W (and --layers L), the text model is widened to W (heads of 64, an MLP of 3W,
L layers) with random weights: on a model that small, decoding is dominated by per-request
work, not by reading weights, which is what batching saves; a wider one shows it (VTMod's files,
whose shapes follow the width, are left out, so masks are ignored there).

Usage: python3 scripts/bench/bench_serve.py [--vti target/release/vti] [--seconds 20]
       [--clients 1,4,8] [--max-tokens 16] [--width 512 --layers 8] [--device cpu|cuda]
       [--max-batch 1,8]
"""

import array
import random

import argparse
import base64
import http.client
import json
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
import zlib

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def png(width, height, pixel):
    """A PNG of width x height RGB pixels, pixel(x, y) -> (r, g, b)."""
    rows = b"".join(
        b"\x00" + bytes(c for x in range(width) for c in pixel(x, y)) for y in range(height)
    )

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows))
            + chunk(b"IEND", b""))


def data_url(data):
    return "data:image/png;base64," + base64.b64encode(data).decode()


def request_body(model, max_tokens, seed):
    frames = [png(192, 128, lambda x, y, k=k: ((x * 3 + k * 50) % 256, (y * 2) % 256, 90))
              for k in range(2)]
    masks = [png(192, 128, lambda x, y: (255 if 80 < x < 110 and y > 60 else 0, 0, 0))
             for _ in range(2)]
    parts = [{"type": "text", "text": "Describe the walk."},
             {"type": "image_url", "image_url": {"url": data_url(frames[0])}},
             {"type": "text", "text": "[Action 1: go forward for 2m]"},
             {"type": "image_url", "image_url": {"url": data_url(frames[1])}}]
    return json.dumps({
        "model": model, "messages": [{"role": "user", "content": parts}],
        "temperature": 0, "seed": seed, "max_tokens": max_tokens,
        "vti": {"masks": [data_url(m) for m in masks]},
    }).encode()


def post(port, body, timeout=300):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=timeout)
    try:
        conn.request("POST", "/v1/chat/completions", body,
                     {"Content-Type": "application/json"})
        resp = conn.getresponse()
        data = resp.read()
        return resp.status, data
    finally:
        conn.close()


def checkpoint(tmp):
    ckpt = os.path.join(tmp, "tiny")
    os.makedirs(ckpt)
    fixtures = os.path.join(ROOT, "tests/fixtures/qwen3vl")
    for name in os.listdir(os.path.join(fixtures, "model")):
        shutil.copy(os.path.join(fixtures, "model", name), ckpt)
    for name in ("vp_encoder.pt", "vp_adapters.pt"):
        shutil.copy(os.path.join(fixtures, "vtmod", name), ckpt)
    return ckpt


def read_safetensors(path):
    with open(path, "rb") as f:
        data = f.read()
    n = struct.unpack("<Q", data[:8])[0]
    header = json.loads(data[8:8 + n])
    header.pop("__metadata__", None)
    return header, data[8 + n:]


def wide_checkpoint(tmp, width, layers):
    """The tiny checkpoint with its text model widened to `width` and `layers` deep (random
    weights from one seeded block, repeated: the values do not matter to a speed test)."""
    src = os.path.join(ROOT, "tests/fixtures/qwen3vl/model")
    ckpt = os.path.join(tmp, "wide")
    os.makedirs(ckpt)
    for name in ("tokenizer.json", "preprocessor_config.json"):
        shutil.copy(os.path.join(src, name), ckpt)
    with open(os.path.join(src, "config.json")) as f:
        cfg = json.load(f)
    tc = cfg["text_config"]
    hd, heads = 64, max(1, width // 64)
    kv = max(1, heads // 2)
    inter, vocab = 3 * width, tc["vocab_size"]
    tc.update(hidden_size=width, intermediate_size=inter, num_attention_heads=heads,
              num_key_value_heads=kv, head_dim=hd, num_hidden_layers=layers)
    tc["rope_scaling"]["mrope_section"] = [16, 8, 8]
    cfg["vision_config"]["out_hidden_size"] = width
    with open(os.path.join(ckpt, "config.json"), "w") as f:
        json.dump(cfg, f)
    header, blob = read_safetensors(os.path.join(src, "model.safetensors"))
    rng = random.Random(0)
    block = array.array("f", (rng.gauss(0, 0.02) for _ in range(4099)))
    tensors = {}

    def random_tensor(shape):
        n = 1
        for d in shape:
            n *= d
        return shape, (block * (n // len(block) + 1))[:n].tobytes()

    def ones(n):
        return [n], array.array("f", [1.0]).tobytes() * n

    t = "model.language_model."
    tensors["lm_head.weight"] = random_tensor([vocab, width])
    tensors[t + "embed_tokens.weight"] = random_tensor([vocab, width])
    tensors[t + "norm.weight"] = ones(width)
    for i in range(layers):
        l = f"{t}layers.{i}."
        tensors[l + "input_layernorm.weight"] = ones(width)
        tensors[l + "post_attention_layernorm.weight"] = ones(width)
        tensors[l + "self_attn.q_proj.weight"] = random_tensor([heads * hd, width])
        tensors[l + "self_attn.k_proj.weight"] = random_tensor([kv * hd, width])
        tensors[l + "self_attn.v_proj.weight"] = random_tensor([kv * hd, width])
        tensors[l + "self_attn.o_proj.weight"] = random_tensor([width, heads * hd])
        tensors[l + "self_attn.q_norm.weight"] = ones(hd)
        tensors[l + "self_attn.k_norm.weight"] = ones(hd)
        tensors[l + "mlp.gate_proj.weight"] = random_tensor([inter, width])
        tensors[l + "mlp.up_proj.weight"] = random_tensor([inter, width])
        tensors[l + "mlp.down_proj.weight"] = random_tensor([width, inter])
    for name, info in header.items():
        if name.startswith("model.visual."):
            if "linear_fc2" in name and ("merger." in name or "deepstack_merger_list" in name):
                shape = [width] + info["shape"][1:]
                tensors[name] = random_tensor(shape)
            else:
                a, b = info["data_offsets"]
                tensors[name] = (info["shape"], blob[a:b])
    out_header, offset = {}, 0
    for name, (shape, data) in tensors.items():
        out_header[name] = {"dtype": "F32", "shape": shape,
                            "data_offsets": [offset, offset + len(data)]}
        offset += len(data)
    head = json.dumps(out_header).encode()
    head += b" " * (-len(head) % 8)
    with open(os.path.join(ckpt, "model.safetensors"), "wb") as f:
        f.write(struct.pack("<Q", len(head)) + head)
        for _, data in tensors.values():
            f.write(data)
    return ckpt


class Server:
    def __init__(self, vti, ckpt, max_batch, device):
        self.proc = subprocess.Popen(
            [vti, "serve", "--model", ckpt, "--device", device, "--served-model-name", "tiny", "--bind",
             "127.0.0.1:0", "--max-batch",
             str(max_batch), "--max-request-bytes", str(4 << 20), "--max-tokens-limit", "256"],
            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        self.lines = []
        self.port = None
        while self.port is None:
            line = self.proc.stderr.readline()
            if not line:
                sys.exit("vti serve exited: " + "".join(self.lines))
            self.lines.append(line)
            m = re.search(r"listening on http://[^:]+:(\d+)/v1", line)
            if m:
                self.port = int(m.group(1))
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line)

    def errors(self):
        """Log lines of server errors (5xx answers, failures, panics)."""
        return sum(1 for l in self.lines
                   if re.search(r" 5\d\d \d+ ms|panicked|failed", l))

    def stop(self):
        self.proc.terminate()
        code = self.proc.wait(timeout=120)
        self.reader.join(timeout=5)
        return code


def abuse(port, stop, results):
    """Malformed and oversized requests while the load runs: each must get a 4xx."""
    bad = [b"{not json", json.dumps({"model": "tiny", "messages": 3}).encode(),
           json.dumps({"model": "tiny", "stream": True, "messages": [
               {"role": "user", "content": "hi"}]}).encode(),
           json.dumps({"model": "tiny", "messages": [{"role": "user", "content": [
               {"type": "image_url", "image_url": {"url": "data:image/png;base64,AAAA"}}]}]}
                      ).encode(),
           b"x" * (5 << 20)]
    i = 0
    while not stop.is_set():
        try:
            status, _ = post(port, bad[i % len(bad)], timeout=60)
        except OSError as e:
            status = "error: %s" % e
        results.append(status)
        i += 1
        time.sleep(0.2)


def run(vti, ckpt, max_batch, clients, seconds, max_tokens, device):
    server = Server(vti, ckpt, max_batch, device)
    latencies, failures = [], []
    lock = threading.Lock()
    deadline = time.monotonic() + seconds

    def client(c):
        n = 0
        while time.monotonic() < deadline:
            body = request_body("tiny", max_tokens, seed=c * 1000 + n)
            t0 = time.monotonic()
            try:
                status, _ = post(server.port, body)
            except OSError as e:
                status = str(e)
            with lock:
                if status == 200:
                    latencies.append(time.monotonic() - t0)
                else:
                    failures.append(status)
            n += 1

    stop = threading.Event()
    abused = []
    side = threading.Thread(target=abuse, args=(server.port, stop, abused))
    side.start()
    start = time.monotonic()
    threads = [threading.Thread(target=client, args=(c,)) for c in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    elapsed = time.monotonic() - start
    stop.set()
    side.join()
    status, _ = post(server.port, request_body("tiny", 4, 0))
    alive = status == 200
    errors = server.errors()
    code = server.stop()
    latencies.sort()

    def pct(p):
        if not latencies:
            return float("nan")
        return latencies[min(len(latencies) - 1, int(p * len(latencies)))]

    return {
        "max_batch": max_batch, "clients": clients, "done": len(latencies),
        "rps": len(latencies) / elapsed, "p50": pct(0.50), "p99": pct(0.99),
        "failed": len(failures), "errors": errors,
        "abuse_4xx": sum(1 for s in abused if isinstance(s, int) and 400 <= s < 500),
        "abuse_total": len(abused), "alive": alive, "exit": code,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vti", default=os.path.join(ROOT, "target/release/vti"))
    ap.add_argument("--seconds", type=float, default=20)
    ap.add_argument("--clients", default="1,4,8")
    ap.add_argument("--max-tokens", type=int, default=16)
    ap.add_argument("--width", type=int, help="widen the text model to this hidden size")
    ap.add_argument("--layers", type=int, default=8, help="its layers (with --width)")
    ap.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    ap.add_argument("--max-batch", default="1,8", help="the server's --max-batch settings to compare")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="vti-bench-serve-")
    try:
        if args.width:
            ckpt = wide_checkpoint(tmp, args.width, args.layers)
            print(f"text model {args.width} wide, {args.layers} layers, random weights, no VTMod",
                  file=sys.stderr)
        else:
            ckpt = checkpoint(tmp)
        rows = []
        for clients in [int(c) for c in args.clients.split(",")]:
            for max_batch in [int(b) for b in args.max_batch.split(",")]:
                r = run(args.vti, ckpt, max_batch, clients, args.seconds, args.max_tokens, args.device)
                print(json.dumps(r), file=sys.stderr)
                rows.append(r)
        print("| clients | --max-batch | requests | requests/s | p50 latency (s) | p99 latency (s) "
              "| failed | server errors | bad requests → 4xx | up after | exit |")
        print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|")
        for r in rows:
            print("| {clients} | {max_batch} | {done} | {rps:.2f} | {p50:.3f} | {p99:.3f} | {failed} "
                  "| {errors} | {abuse_4xx}/{abuse_total} | {up} | {exit} |".format(
                      up="yes" if r["alive"] else "NO", **r))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
