"""Spike-by-spike agreement of infer-core's f32 and fixed-point paths with PyTorch run in
f32 and in f64 on the same calls.

`lsdppo crosscheck --model m.sdp --dump-calls calls.safetensors` records every
teacher-forced denoiser call of its comparison: the observation of each chunk, the x^t
infer-core's f32 path saw before each step, and the spikes both infer-core paths emitted
on it. This module runs the same calls through the PyTorch model of the blob's weights
(`m.safetensors`, the sidecar `lsdppo export` writes), once in f32 (another summation
order: the BLAS behind torch) and once in f64 (the f32 weights widened exactly, so its
spikes are those of exact arithmetic on the blob's weights up to f64 rounding), and prints
one JSON line: for each PyTorch dtype and each infer-core path, the calls in which any
spike differed and the agreement per LIF layer. Against f64 it says how far each path is
from exact arithmetic; f32 against f64 is the floor an f32 implementation itself sits at.

    python -m lsdppo_ref.spikes --safetensors m.safetensors --calls calls.safetensors
"""

from __future__ import annotations

import argparse
import copy
import json
import sys


def load_calls(path: str):
    from safetensors import safe_open

    with safe_open(path, framework="pt") as f:
        need = {"obs", "x", "spikes_f32", "spikes_fixed"}
        missing = need - set(f.keys())
        if missing:
            raise ValueError(f"{path}: no tensor(s) {sorted(missing)} (not written by crosscheck --dump-calls?)")
        return {k: f.get_tensor(k) for k in need}


def normalization(path: str):
    from safetensors import safe_open

    with safe_open(path, framework="pt") as f:
        return f.get_tensor("normalization.obs_min"), f.get_tensor("normalization.obs_max")


def reference_spikes(net, calls, lo, hi, batch: int):
    """The model's spikes on every dumped call, shaped like the dump (C, K, T, L, H)."""
    import torch

    cfg = net.cfg
    dtype = next(net.parameters()).dtype
    obs, x = calls["obs"], calls["x"]
    c, k = x.shape[0], x.shape[1]
    # infer-core's f32 normalisation, in f32: ((o - lo) / (hi - lo + 1e-6)) * 2 - 1.
    s = ((obs - lo) / (hi - lo + 1e-6)) * 2.0 - 1.0
    # The exported blob runs SDLI at psi_max (a blob whose psi was rewritten afterwards,
    # e.g. by `lsdppo sweep --psi`, no longer matches its safetensors file).
    psi = cfg.sdli.psi_max if cfg.sdli is not None else 0.0
    shape = tuple(calls["spikes_f32"].shape)
    out = torch.zeros(shape, dtype=torch.uint8)
    steps = torch.arange(k)
    with torch.no_grad():
        for start in range(0, c, batch):
            end = min(c, start + batch)
            n = end - start
            xb = x[start:end].reshape(n * k, -1).to(dtype)
            sb = s[start:end].repeat_interleave(k, dim=0).to(dtype)
            kb = steps.repeat(n)
            rec = []
            net(xb, kb, sb, psi, record=rec)
            # rec[j][tau]: (n*K, H) -> (n, K, T, L, H)
            st = torch.stack([torch.stack(layer, dim=1) for layer in rec], dim=2)
            out[start:end] = st.reshape(n, k, shape[2], shape[3], shape[4]).to(torch.uint8)
    return out


def compare(a, b, names):
    """Calls with any differing spike, and the agreement per LIF layer."""
    diff = a != b  # (C, K, T, L, H)
    per_call = diff.flatten(start_dim=2).any(dim=2)
    per_layer = 1.0 - diff.transpose(0, 3).reshape(diff.shape[3], -1).float().mean(dim=1)
    return {
        "calls_with_spike_mismatch": int(per_call.sum()),
        "layers": [{"name": n, "agreement": float(v)} for n, v in zip(names, per_layer)],
    }


def layer_names(cfg) -> list[str]:
    names = ["input_proj"]
    for m in range(cfg.blocks):
        names += [f"block{m}.fc1", f"block{m}.fc2"]
    return names


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lsdppo_ref.spikes", description=__doc__.split("\n\n")[0])
    p.add_argument("--safetensors", required=True, help="the blob's weights (sidecar of lsdppo export)")
    p.add_argument("--calls", required=True, help="written by lsdppo crosscheck --dump-calls")
    p.add_argument("--batch", type=int, default=25, help="chunks per forward batch")
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(args.threads)
    from .model import load_safetensors

    net32 = load_safetensors(args.safetensors)
    if net32.cfg.kind != "snn":
        raise SystemExit("an ANN has no spikes to compare")
    calls = load_calls(args.calls)
    lo, hi = normalization(args.safetensors)
    names = layer_names(net32.cfg)
    c, k, t, l, h = calls["spikes_f32"].shape
    if (t, l, h) != (net32.cfg.snn_t, len(names), net32.cfg.hidden) or calls["obs"].shape[1] != net32.cfg.obs_dim:
        raise SystemExit(f"{args.calls}: spike shape {(t, l, h)} is not this network's")
    net64 = copy.deepcopy(net32).double()
    ref = {
        "torch_f32": reference_spikes(net32, calls, lo, hi, args.batch),
        "torch_f64": reference_spikes(net64, calls, lo, hi, args.batch),
    }
    out = {"calls": c * k, "torch": torch.__version__}
    for name, spikes in ref.items():
        out[name] = {
            "infer_f32": compare(calls["spikes_f32"], spikes, names),
            "infer_fixed": compare(calls["spikes_fixed"], spikes, names),
        }
    out["torch_f32_vs_f64"] = compare(ref["torch_f32"], ref["torch_f64"], names)
    out["infer_fixed_vs_f32"] = compare(calls["spikes_fixed"], calls["spikes_f32"], names)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
