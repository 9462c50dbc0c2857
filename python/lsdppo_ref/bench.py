"""Times the PyTorch reference as `lsdppo bench train|infer` time the Rust side.

* `train`: one pretraining step on a batch (default 256) of seeded random windows in
  [-1, 1]: k ~ U{0..K-1}, eps ~ N(0, I), x_k = sqrt(ab_k) x0 + sqrt(1 - ab_k) eps, forward,
  MSE on eps, backward, AdamW (lr 1e-4, weight decay 1e-6) and the EMA (0.995, every 10
  steps) - the work of one epoch of one batch in `lsdppo bench train`.
* `infer`: one batch-1 action chunk, all K denoising steps (DDPM noise), median time.

The network comes from `--config` (the trainer's `SdpConfig` JSON) with PyTorch's default
initialisation. Prints one JSON line. Not a correctness check (see `parity`).

    python -m lsdppo_ref.bench train --config '{"obs_dim":31,"action_dim":7,...}' --seconds 3
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def _setup(args):
    import torch

    torch.set_num_threads(args.threads)
    # Inter-op threads must be set before any parallel work; ignore if already fixed.
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass
    torch.manual_seed(args.seed)
    from .model import Schedule, Sdp, SdpConfig

    cfg = SdpConfig.from_json(args.config)
    net = Sdp(cfg)
    return torch, net, cfg, Schedule(cfg.k_steps)


def _info(torch, args) -> dict:
    return {
        "torch": torch.__version__,
        "threads": torch.get_num_threads(),
        "mkldnn": bool(torch.backends.mkldnn.is_available()),
        "cpu_capability": getattr(torch.backends.cpu, "get_cpu_capability", lambda: "unknown")(),
    }


def bench_train(args) -> dict:
    torch, net, cfg, sched = _setup(args)
    b = args.batch
    g = torch.Generator().manual_seed(args.seed + 1)
    x0 = torch.rand(b, cfg.chunk_len(), generator=g) * 2 - 1
    s = torch.rand(b, cfg.obs_dim, generator=g) * 2 - 1
    ab = sched.alpha_bar.to(torch.float32)
    psi = cfg.sdli.psi_max if cfg.sdli is not None else 0.0
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4, weight_decay=1e-6)
    params = list(net.parameters())
    ema = [p.detach().clone() for p in params]
    step_no = [0]

    def step():
        k = torch.randint(0, cfg.k_steps, (b,))
        eps = torch.randn(b, cfg.chunk_len())
        a = ab[k][:, None]
        xk = a.sqrt() * x0 + (1 - a).sqrt() * eps
        loss = torch.nn.functional.mse_loss(net(xk, k, s, psi), eps)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step_no[0] += 1
        if step_no[0] % 10 == 0:
            with torch.no_grad():
                torch._foreach_lerp_(ema, [p.detach() for p in params], 1 - 0.995)
        return loss

    step()
    start, steps = time.perf_counter(), 0
    while steps < 3 or time.perf_counter() - start < args.seconds:
        step()
        steps += 1
    elapsed = time.perf_counter() - start
    return {"samples_per_s": steps * b / elapsed, "steps": steps, "batch": b, **_info(torch, args)}


def bench_infer(args) -> dict:
    torch, net, cfg, sched = _setup(args)
    s = torch.rand(1, cfg.obs_dim) * 2 - 1
    psi = cfg.sdli.psi_max if cfg.sdli is not None else 0.0
    steps = [torch.tensor([t]) for t in range(cfg.k_steps)]

    def chunk():
        with torch.inference_mode():
            x = torch.randn(1, cfg.chunk_len())
            for t in reversed(range(cfg.k_steps)):
                eps = net(x, steps[t], s, psi)
                x = sched.step(t, x, eps, torch.randn_like(x).clamp(-3, 3) if t > 0 else None)
            return x.clamp(-1, 1)

    chunk()
    times = []
    start = time.perf_counter()
    while len(times) < 5 or time.perf_counter() - start < args.seconds:
        t0 = time.perf_counter()
        chunk()
        times.append((time.perf_counter() - t0) * 1e6)
        if len(times) >= 10_000:
            break
    times.sort()
    return {"chunk_us": times[len(times) // 2], "runs": len(times), **_info(torch, args)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m lsdppo_ref.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("what", choices=["train", "infer"])
    p.add_argument("--config", required=True, help="the trainer's SdpConfig as JSON")
    p.add_argument("--seconds", type=float, default=3.0, help="minimum measuring time")
    p.add_argument("--threads", type=int, default=2, help="torch intra-op threads (default 2)")
    p.add_argument("--batch", type=int, default=256, help="training batch (train only)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if not args.seconds > 0:
        p.error("--seconds must be positive")
    out = bench_train(args) if args.what == "train" else bench_infer(args)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
