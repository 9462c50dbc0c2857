#!/usr/bin/env python3
"""How the staged reward treats a release, measured on recorded episodes.

For every successful episode of a dataset (default: the recipe demonstrations
data/recipe/<task>.demos), find the last reward peak before the first success step
and report: the drop from that peak to the lowest reward before success, the steps from
the peak to success, and whether holding the peak reward until the time limit would
return more than what the episode earned (its recorded rewards from the peak on, then 1
per step up to the time limit if the recording stops earlier: the reward while
successful). A large drop means the reward punishes the release that
success needs; "holding beats succeeding" means it prefers never letting go.
Usage: python3 scripts/reward-dip.py [FILE.demos ...]   (JSON datasets of lsdppo)
"""
import json
import pathlib
import statistics
import sys

files = sys.argv[1:] or [f"data/recipe/{t}.demos" for t in ["hatch", "stow", "cap", "panel", "drawer"]]
print("| dataset | successful episodes | time limit | drop from the last peak before success (median) | steps from it to success (median) | holding the peak beats succeeding |")
print("|---|---|---|---|---|---|")
for f in files:
    d = json.loads(pathlib.Path(f).read_text())
    horizon = d["spec"]["max_episode_steps"]
    drops, gaps, beats, n = [], [], 0, 0
    for e in d["episodes"]:
        r, s = e["rewards"], e["successes"]
        if True not in s:
            continue
        k = s.index(True)
        n += 1
        if k == 0:
            drops.append(0.0)
            gaps.append(0)
            continue
        peak = max(r[:k])
        at = max(i for i, x in enumerate(r[:k]) if x == peak)
        drops.append(peak - min(r[at:k]))
        gaps.append(k - at)
        earned = sum(r[at:]) + (horizon - len(r)) * 1.0
        beats += (horizon - at) * peak > earned
    if n == 0:
        print(f"| {f} | 0 | {horizon} | | | |")
        continue
    print(f"| {f} | {n} | {horizon} | {statistics.median(drops):.2f} | {statistics.median(gaps):.0f} | {beats} of {n} |")
