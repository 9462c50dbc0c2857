#!/usr/bin/env python3
"""Prints the pretraining-study table of docs/RESULTS.md from runs/study/<task>/*.json."""
import json
import pathlib
import struct
import sys


def width(d, task):
    """H and M of the exported network, read from the safetensors header beside the blob."""
    try:
        with open(d / f"{task}.safetensors", "rb") as f:
            n = struct.unpack("<Q", f.read(8))[0]
            header = json.loads(f.read(n))
    except (OSError, ValueError, struct.error):
        return "?"
    hidden = header.get("decoder.weight", {}).get("shape", [0, 0])[1]
    blocks = len({k.split(".")[0] for k in header if k.startswith("block")})
    return f"H {hidden}, M {blocks}" if blocks else f"H {hidden}"

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "runs/study")
rows = []
rates = []
for task in ["hatch", "stow", "cap", "panel", "drawer"]:
    d = root / task
    try:
        ev = json.loads((d / "eval.json").read_text())
        pre = json.loads((d / "pretrain.json").read_text())
        secs = json.loads((d / "train_time.json").read_text())["train_seconds"]
    except (OSError, ValueError, KeyError):
        rows.append(f"| {task} | not run yet | | | | | | |")
        continue
    lo, hi = ev["success_ci95"]
    rates.append(ev["success_rate"])
    rows.append(
        f"| {task} | {width(d, task)} | {ev['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | {ev['avg_return']:.1f} | "
        f"{pre['epochs']} epochs, {secs / 60:.1f} min | {pre['loss']:.4f} | "
        f"{ev['energy_uj_per_chunk']:.2f} | {ev['ann_energy_uj_per_chunk']:.2f} |"
    )
print("| task | network | success [95 % CI] (100 episodes) | return | training | final loss | µJ/chunk SNN (FP32) | µJ/chunk ANN |")
print("|---|---|---|---|---|---|---|---|")
print("\n".join(rows))
if rates:
    print(f"\nAverage success over the {len(rates)} tasks run: {sum(rates) / len(rates):.2f}.")
