"""Saving a PyTorch model as a `.safetensors` file in the conventions `lsdppo export`
writes and `lsdppo import` reads (train/src/export.rs, train/src/import.rs).

The file holds every parameter under its export name (`time.fc1.weight` [out, in],
`....bias` [out], LayerNorm `....norm.weight` / `....norm.bias` [n]), f32, the
normalisation ranges as `normalization.obs_min|obs_max|action_min|action_max`, and the
metadata `format` = `pt`, `sdp_config` (the network config as the trainer's JSON spells it)
and the export options `task`, `weight_bits`, `with_f32`, `std_floor`. `lsdppo import
--safetensors F --out m.sdp` turns it into an infer-core blob.

    python -m lsdppo_ref.save --config cfg.json --out m.safetensors [--seed 0] [--task hatch]
    python -m lsdppo_ref.save --load trained.safetensors --out copy.safetensors

Prints one JSON line (path, parameter count, config). Not for training.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import Optional, Sequence

TASKS = ("hatch", "stow", "cap", "panel", "drawer", "none")


def config_json(cfg) -> str:
    """The `SdpConfig` as the trainer's serde JSON spells it (every field, `sdli` null or an
    object)."""
    d = dataclasses.asdict(cfg)
    if cfg.sdli is None:
        d["sdli"] = None
    return json.dumps(d)


def save_safetensors(
    net,
    path: str,
    obs_min: Sequence[float],
    obs_max: Sequence[float],
    action_min: Sequence[float],
    action_max: Sequence[float],
    task: str = "none",
    weight_bits: int = 16,
    with_f32: bool = True,
    std_floor: float = 1e-3,
) -> int:
    """Writes `net` (a `model.Sdp`) and its normalisation ranges to `path`; returns the number
    of parameters. The ranges have `obs_dim` and `action_dim` entries, min <= max."""
    import torch
    from safetensors.torch import save_file

    cfg = net.cfg
    if task not in TASKS:
        raise ValueError(f"task {task!r}: one of {', '.join(TASKS)}")
    if weight_bits not in (8, 16):
        raise ValueError(f"weight_bits {weight_bits}: 8 or 16")
    for name, v, n in (
        ("obs_min", obs_min, cfg.obs_dim),
        ("obs_max", obs_max, cfg.obs_dim),
        ("action_min", action_min, cfg.action_dim),
        ("action_max", action_max, cfg.action_dim),
    ):
        if len(v) != n:
            raise ValueError(f"{name}: {len(v)} values, the network needs {n}")
    tensors = {
        name: p.detach().to(torch.float32).contiguous().clone() for name, p in net.tensors().items()
    }
    for name, v in (
        ("obs_min", obs_min),
        ("obs_max", obs_max),
        ("action_min", action_min),
        ("action_max", action_max),
    ):
        tensors[f"normalization.{name}"] = torch.tensor(list(v), dtype=torch.float32)
    meta = {
        "format": "pt",
        "sdp_config": config_json(cfg),
        "task": task,
        "weight_bits": str(weight_bits),
        "with_f32": "true" if with_f32 else "false",
        # repr of a Python float parses back to the same value; Rust reads it as f32.
        "std_floor": repr(float(std_floor)),
    }
    save_file(tensors, path, metadata=meta)
    return sum(p.numel() for p in net.tensors().values())


def _ranges(path: str):
    from safetensors import safe_open

    with safe_open(path, framework="pt") as f:
        return [f.get_tensor(f"normalization.{n}").tolist() for n in ("obs_min", "obs_max", "action_min", "action_max")]


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m lsdppo_ref.save", description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", help="SdpConfig JSON text or a .json file: a freshly initialised model")
    src.add_argument("--load", help="a .safetensors in the export conventions: its model and ranges")
    p.add_argument("--out", required=True, help="the .safetensors file to write")
    p.add_argument("--seed", type=int, default=0, help="torch.manual_seed before initialising")
    p.add_argument("--ln-gain", type=float, default=1.0, help="scale every LayerNorm gain (test networks spike more)")
    p.add_argument("--obs-range", type=float, nargs=2, default=(-1.0, 1.0), metavar=("MIN", "MAX"))
    p.add_argument("--action-range", type=float, nargs=2, default=(-1.0, 1.0), metavar=("MIN", "MAX"))
    p.add_argument("--task", default="none", choices=TASKS)
    p.add_argument("--weight-bits", type=int, default=16, choices=(8, 16))
    p.add_argument("--no-f32", action="store_true", help="ask `lsdppo import` for a blob without f32 weights")
    p.add_argument("--std-floor", type=float, default=1e-3)
    args = p.parse_args(argv)
    import torch

    from .model import Sdp, SdpConfig, load_safetensors

    if args.load:
        net = load_safetensors(args.load)
        obs_min, obs_max, act_min, act_max = _ranges(args.load)
    else:
        text = args.config
        if not text.lstrip().startswith("{"):
            with open(text) as f:
                text = f.read()
        torch.manual_seed(args.seed)
        net = Sdp(SdpConfig.from_json(text))
        c = net.cfg
        obs_min, obs_max = [args.obs_range[0]] * c.obs_dim, [args.obs_range[1]] * c.obs_dim
        act_min, act_max = [args.action_range[0]] * c.action_dim, [args.action_range[1]] * c.action_dim
    if args.ln_gain != 1.0:
        with torch.no_grad():
            for m in net.norms.values():
                m.weight.mul_(args.ln_gain)
    n = save_safetensors(
        net, args.out, obs_min, obs_max, act_min, act_max,
        task=args.task, weight_bits=args.weight_bits, with_f32=not args.no_f32, std_floor=args.std_floor,
    )
    print(json.dumps({"out": args.out, "parameters": n, "sdp_config": json.loads(config_json(net.cfg))}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
