"""Parity of the PyTorch reference with the Rust side on one exported model.

Loads the network from the `.safetensors` that `lsdppo export` writes and compares it with
a reference JSON that `lsdppo bench parity-ref --safetensors F --blob B` prints (run here
unless `--reference FILE` gives one already written):

1. eps_hat on seeded random inputs (x, k, s) against the trainer's f32 forward on the same
   weights: max |difference| <= `--tol` (default 1e-5).
2. The whole action chunk of infer-core's f32 path (`act` on the blob, mean path: no noise
   after the initial draw, whose x^K the reference gives) against the reference's own
   K-step chain from its eps_hat: |difference| <= `--tol` times each action's range.

Exit status 0 when both hold, 1 otherwise; prints one JSON line with the worst errors.
Not a benchmark (see `bench`).

    python -m lsdppo_ref.parity --safetensors m.safetensors --blob m.sdp --lsdppo target/release/lsdppo
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys


def reference_json(args) -> dict:
    if args.reference:
        with open(args.reference) as f:
            return json.load(f)
    cmd = [
        args.lsdppo, "bench", "parity-ref", "--safetensors", args.safetensors, "--blob", args.blob,
        "--samples", str(args.samples), "--seed", str(args.seed),
    ]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def check(net, ref: dict, tol: float, grad_tol: float) -> dict:
    import torch

    from .model import Schedule

    cfg = net.cfg
    e = ref["eps"]
    x = torch.tensor(e["x"], dtype=torch.float32)
    k = torch.tensor(e["k"], dtype=torch.long)
    s = torch.tensor(e["s"], dtype=torch.float32)
    want = torch.tensor(e["eps"], dtype=torch.float32)
    with torch.no_grad():
        got = net(x, k, s, e["psi"])
    eps_err = (got - want).abs()
    worst = int(eps_err.max(dim=1).values.argmax())
    out = {
        "eps_samples": len(e["k"]),
        "eps_max_abs_diff": float(eps_err.max()),
        "eps_worst_sample": worst,
        "eps_max_abs": float(want.abs().max()),
    }
    chain = ref.get("chain", {})
    cases = chain.get("cases", [])
    if cases:
        sched = Schedule(cfg.k_steps, chain["std_floor"])
        lo = torch.tensor(chain["action_min"], dtype=torch.float32)
        hi = torch.tensor(chain["action_max"], dtype=torch.float32)
        d = cfg.action_dim
        rng = (hi - lo).repeat(cfg.horizon)
        worst_rel = 0.0
        for case in cases:
            xt = torch.tensor([case["x_init"]], dtype=torch.float32)
            st = torch.tensor([case["obs_norm"]], dtype=torch.float32)
            with torch.no_grad():
                for t in reversed(range(cfg.k_steps)):
                    eps = net(xt, torch.tensor([t]), st, chain["psi"])
                    xt = sched.step(t, xt, eps, None)
            v = xt[0].clamp(-1.0, 1.0)
            act = (v + 1.0) / 2.0 * (hi.repeat(cfg.horizon) - lo.repeat(cfg.horizon) + 1e-6) + lo.repeat(cfg.horizon)
            want_a = torch.tensor(case["actions"], dtype=torch.float32)
            worst_rel = max(worst_rel, float(((act - want_a).abs() / rng).max()))
        assert d * cfg.horizon == len(cases[0]["actions"])
        out["chain_cases"] = len(cases)
        out["chain_max_rel_diff"] = worst_rel
    else:
        out["chain_cases"] = 0
        out["chain_skipped"] = chain.get("skipped", "no chain cases in the reference")
    g = ref.get("grad")
    if g:
        n = g["samples"]
        target = torch.tensor(g["target"], dtype=torch.float32)
        net.zero_grad(set_to_none=True)
        loss = torch.nn.functional.mse_loss(net(x[:n], k[:n], s[:n], e["psi"]), target)
        loss.backward()
        worst, worst_name = 0.0, ""
        for name, p in net.tensors().items():
            want_g = torch.tensor(g["grads"][name], dtype=torch.float32).reshape(p.shape)
            # Relative to the tensor's largest gradient: sums over the batch in another order.
            rel = float((p.grad - want_g).abs().max() / want_g.abs().max().clamp_min(1e-12))
            if rel > worst:
                worst, worst_name = rel, name
        out["grad_loss_diff"] = abs(float(loss.detach()) - g["loss"])
        out["grad_max_rel_diff"] = worst
        out["grad_worst_tensor"] = worst_name
    out["tol"] = tol
    out["grad_tol"] = grad_tol
    out["ok"] = (
        out["eps_max_abs_diff"] <= tol
        and out.get("chain_max_rel_diff", 0.0) <= tol
        and out.get("grad_max_rel_diff", 0.0) <= grad_tol
    )
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lsdppo_ref.parity", description=__doc__.split("\n\n")[0])
    p.add_argument("--safetensors", required=True, help="weights written by `lsdppo export`")
    p.add_argument("--blob", required=True, help="the .sdp blob exported beside them")
    p.add_argument("--reference", help="a JSON already printed by `lsdppo bench parity-ref`")
    p.add_argument("--lsdppo", default="lsdppo", help="the lsdppo binary (default: on PATH)")
    p.add_argument("--samples", type=int, default=64, help="random eps_hat inputs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--tol", type=float, default=1e-5, help="eps_hat and chain tolerance")
    p.add_argument(
        "--grad-tol", type=float, default=1e-4,
        help="training-step gradients: max difference over the tensor's largest gradient",
    )
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    from .model import load_safetensors

    net = load_safetensors(args.safetensors)
    out = check(net, reference_json(args), args.tol, args.grad_tol)
    print(json.dumps(out))
    return 0 if out["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
