#!/usr/bin/env python3
"""Throughput and latency of `vti serve` with batching on (--max-batch 8) and off (--max-batch 1).

Assembles the tiny random checkpoint of tests/fixtures/qwen3vl (with VTMod) in a temporary
folder, starts `vti serve` on a free port, and runs N concurrent clients (threads, http.client)
for a bounded time each, every request carrying two PNG frames and their masks. While the load
runs, a side thread sends malformed and oversized requests and checks that each gets a 4xx and
that the server stays up. Prints a Markdown table. Python's standard library only.

Usage: python3 scripts/bench/bench_serve.py [--vti target/release/vti] [--seconds 20]
       [--clients 1,4,8] [--max-tokens 16]
"""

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


class Server:
    def __init__(self, vti, ckpt, max_batch):
        self.proc = subprocess.Popen(
            [vti, "serve", "--model", ckpt, "--bind", "127.0.0.1:0", "--max-batch",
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


def run(vti, ckpt, max_batch, clients, seconds, max_tokens):
    server = Server(vti, ckpt, max_batch)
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
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="vti-bench-serve-")
    try:
        ckpt = checkpoint(tmp)
        rows = []
        for clients in [int(c) for c in args.clients.split(",")]:
            for max_batch in (1, 8):
                r = run(args.vti, ckpt, max_batch, clients, args.seconds, args.max_tokens)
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
