#!/usr/bin/env python3
"""Prints the i8-against-i16 table of scripts/quant-check.sh from runs/quant/<task>/i{16,8}/:
success with its 95 % interval, whether the i8 rate lies inside the i16 interval, a
two-sided two-proportion z-test of the difference, and the energy per chunk."""
import json
import math
import pathlib
import sys

root = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "runs/quant")


def two_sided_p(s1, n1, s2, n2):
    """Two-sided p of the pooled two-proportion z-test (1.0 when both rates are 0 or 1)."""
    p = (s1 + s2) / (n1 + n2)
    se = math.sqrt(p * (1 - p) * (1 / n1 + 1 / n2))
    if se == 0:
        return 1.0
    z = abs(s1 / n1 - s2 / n2) / se
    return math.erfc(z / math.sqrt(2))


print("| task | i16 [95 % CI] | i8 per-channel [95 % CI] | i8 inside the i16 interval | p (two-sided) | µJ/chunk i16 → i8 (int presets) |")
print("|---|---|---|---|---|---|")
inside_all = True
not_below_all = True
for task in ["hatch", "stow", "cap", "panel", "drawer"]:
    try:
        a = json.loads((root / task / "i16" / "eval.json").read_text())
        b = json.loads((root / task / "i8" / "eval.json").read_text())
    except (OSError, ValueError):
        print(f"| {task} | not run yet | | | | |")
        inside_all = False
        not_below_all = False
        continue
    (lo, hi), (blo, bhi) = a["success_ci95"], b["success_ci95"]
    na, nb = a["episodes"], b["episodes"]
    sa, sb = round(a["success_rate"] * na), round(b["success_rate"] * nb)
    # A small slack: the Wilson bounds of 0 or n successes are 0 and 1 up to rounding.
    inside = lo - 1e-9 <= b["success_rate"] <= hi + 1e-9
    below = b["success_rate"] < lo - 1e-9
    inside_all &= inside
    not_below_all &= not below
    ea = a["energy_uj_per_chunk_by_preset"]["int16_45nm"]
    eb = b["energy_uj_per_chunk_by_preset"]["int8_45nm"]
    print(
        f"| {task} | {a['success_rate']:.3f} [{lo:.3f}, {hi:.3f}] | {b['success_rate']:.3f} [{blo:.3f}, {bhi:.3f}] | "
        f"{'yes' if inside else ('**no** (below)' if below else 'no (above)')} | {two_sided_p(sa, na, sb, nb):.2f} | {ea:.2f} → {eb:.2f} |"
    )
print(f"\ni8 inside the i16 interval on every task: {'yes' if inside_all else 'no'}.")
print(f"i8 not below the i16 interval on any task: {'yes' if not_below_all else 'no'}.")
