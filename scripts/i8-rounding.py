#!/usr/bin/env python3
"""RMS rounding error of i8 weights per tensor, the row scales of blob format 3 (2^frac)
against those of format 4 (m · 2^-(frac + 7), m = ceil(max|w| · 2^(frac + 7) / 127) in
1..128), on the f32 weights of an exported safetensors file. Needs numpy and safetensors
(python/.venv after scripts/setup-pytorch-ref.sh).
Usage: python/.venv/bin/python scripts/i8-rounding.py MODEL.safetensors
"""
import sys

import numpy as np
from safetensors.numpy import load_file

print("| tensor | shape | RMS error, 2^frac | RMS error, m · 2^-(frac+7) | ratio |")
print("|---|---|---|---|---|")
for name, v in sorted(load_file(sys.argv[1]).items()):
    if not name.endswith(".weight") or v.ndim != 2:
        continue
    w = v.astype(np.float64)  # [out][in]: one scale per output row
    a = np.abs(w).max(axis=1, keepdims=True)
    frac = np.zeros_like(a)
    for f in range(24, -1, -1):  # the most fractional bits (<= 24) with a * 2^frac <= 127
        frac = np.where((frac == 0) & (a * 2.0**f <= 127), f, frac)
    pow2 = 2.0**frac
    m = np.clip(np.ceil(a * 2.0 ** (frac + 7) / 127), 1, 128)
    mul = 2.0 ** (frac + 7) / m
    rms = lambda s: np.sqrt(((np.clip(np.round(w * s), -127, 127) / s - w) ** 2).mean())
    e2, em = rms(pow2), rms(mul)
    print(f"| {name} | {w.shape[0]}×{w.shape[1]} | {e2:.3e} | {em:.3e} | {e2 / em:.2f} |")
