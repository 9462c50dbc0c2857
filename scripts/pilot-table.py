#!/usr/bin/env python3
"""Prints the table of the pretraining pilots (scripts/bc-pilots.sh) from
runs/bc-pilots/<name>/*.json: success with its 95 % interval, return, training time and
final loss, one row per finished pilot."""
import json
import pathlib
import sys

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "runs/bc-pilots")
print("| pilot | success [95 % CI] (100 episodes) | return | training | final loss |")
print("|---|---|---|---|---|")
for d in sorted(p for p in root.iterdir() if p.is_dir()):
    try:
        ev = json.loads((d / "eval.json").read_text())
        pre = json.loads((d / "pretrain.json").read_text())
        secs = json.loads((d / "train_time.json").read_text())["train_seconds"]
    except (OSError, ValueError, KeyError):
        print(f"| {d.name} | not finished | | | |")
        continue
    lo, hi = ev["success_ci95"]
    print(
        f"| {d.name} | {ev['success_rate']:.2f} [{lo:.2f}, {hi:.2f}] | {ev['avg_return']:.1f} | "
        f"{pre['epochs']} epochs, {secs / 60:.1f} min | {pre['loss']:.4f} |"
    )
