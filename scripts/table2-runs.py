#!/usr/bin/env python3
"""Rebuilds a runs folder from Table II as docs/RESULTS.md prints it, for `lsdppo report`
when the original run folders are not at hand (a fresh clone): one
<out>/<task>/<method>/eval.json per cell of the SR table (success rate and interval),
with the EC table's energy per chunk and the AR table's return. Only what the tables
print is written (two decimals of success, two of energy), so the plots drawn from it
are the table's numbers, not a re-evaluation.

usage: python3 scripts/table2-runs.py [RESULTS.md] [OUT]   (default docs/RESULTS.md runs/table2)
"""
import json
import os
import re
import sys

src = sys.argv[1] if len(sys.argv) > 1 else "docs/RESULTS.md"
out = sys.argv[2] if len(sys.argv) > 2 else "runs/table2"
text = open(src, encoding="utf-8").read()
start = text.index("## Table II")
section = text[start:text.index("\n## ", start + 1)]

# Printed names of the methods → their run folder names (report::runs::METHODS).
folders = {
    "GBC": "gbc", "GBC (sampled actions)": "gbc-sample", "PPO": "ppo",
    "PPO (sampled actions)": "ppo-sample", "GPPO": "gppo",
    "GPPO (sampled actions)": "gppo-sample", "DP": "dp", "DPPO": "dppo", "SDP": "sdp",
    "SDPPO": "sdppo", "L-SDPPO": "l-sdppo", "SDPPO (best validation)": "sdppo-best",
    "L-SDPPO (best validation)": "l-sdppo-best",
}


def table(title):
    """The rows of the Markdown table under the bold `title`: {method: [cells]}, tasks."""
    at = section.index(f"**{title}**")
    lines = []
    for l in section[at:].splitlines()[1:]:
        if l.startswith("|"):
            lines.append(l)
        elif lines:
            break  # the table ended
    head = [c.strip() for c in lines[0].strip("|").split("|")]
    tasks = head[1:-1]  # the last column is the average
    rows = {}
    for l in lines[2:]:
        cells = [c.strip() for c in l.strip("|").split("|")]
        rows[cells[0]] = cells[1:1 + len(tasks)]
    return rows, tasks


sr, tasks = table("SR")
ec, _ = table("EC (µJ per chunk)")
ar, _ = table("AR")
n = 0
for method, cells in sr.items():
    for i, task in enumerate(tasks):
        m = re.fullmatch(r"([\d.]+) \[([\d.]+), ([\d.]+)\]", cells[i])
        if not m:
            sys.exit(f"{src}: SR cell `{cells[i]}` of {method}/{task} is not `r [lo, hi]`")
        e = ec[method][i]
        row = {"task": task, "episodes": 100, "success_rate": float(m[1]),
               "success_ci95": [float(m[2]), float(m[3])],
               "avg_return": float(ar[method][i]),
               "energy_uj_per_chunk": None if e in ("—", "-") else float(e)}
        d = os.path.join(out, task, folders[method])
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "eval.json"), "w") as f:
            f.write(json.dumps(row) + "\n")
        n += 1
print(f"{n} eval.json files under {out} ({len(sr)} methods × {len(tasks)} tasks)")
