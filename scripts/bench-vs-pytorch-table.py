#!/usr/bin/env python3
"""Markdown tables (median over repetitions, and the range) from the JSON lines that
scripts/bench-vs-pytorch.sh appends. Usage: scripts/bench-vs-pytorch-table.py FILE.jsonl"""
import json
import statistics
import sys
from collections import defaultdict

rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
cpu = rows[0]["result"]["cpu"] if rows else {}
print(f"cpu: {cpu.get('model')} ({cpu.get('simd')}, {cpu.get('threads')} threads); "
      f"load average 1 min: {', '.join(str(r['load_avg_1m']) for r in rows)}")
med = lambda v: f"{statistics.median(v):,.0f} ({min(v):,.0f}–{max(v):,.0f})"  # noqa: E731
medf = lambda v, d=2: f"{statistics.median(v):.{d}f} ({min(v):.{d}f}–{max(v):.{d}f})"  # noqa: E731
train, infer = defaultdict(list), defaultdict(list)
for r in rows:
    for c in r["result"]["configs"]:
        (train if r["bench"] == "train" else infer)[(c["name"], c.get("path"))].append(c)
if train:
    print("\n| network | PyTorch samples/s | ours samples/s | ours / PyTorch |\n|---|---|---|---|")
    for (name, _), cs in train.items():
        print(f"| {name} H {cs[0]['hidden']} M {cs[0]['blocks']} | {med([c['pytorch_samples_per_s'] for c in cs])} "
              f"| {med([c['samples_per_s'] for c in cs])} | {medf([c['ratio_vs_pytorch'] for c in cs])}× |")
if infer:
    print("\n| config | PyTorch chunk µs | fixed µs | f32 µs | PyTorch / fixed | PyTorch / f32 |\n|---|---|---|---|---|---|")
    for name in dict.fromkeys(n for n, _ in infer):
        fx, f3 = infer[(name, "fixed")], infer[(name, "f32")]
        print(f"| {name} | {med([c['pytorch_us'] for c in fx])} | {med([c['act_us'] for c in fx])} "
              f"| {med([c['act_us'] for c in f3])} | {medf([c['ratio_vs_pytorch'] for c in fx], 1)}× "
              f"| {medf([c['ratio_vs_pytorch'] for c in f3], 1)}× |")
