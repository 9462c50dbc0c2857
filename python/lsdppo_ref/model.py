"""The SDP and the ANN diffusion MLP of docs/METHOD.md section 1 in PyTorch.

Written from the network contract (train/src/sdp.rs, infer-core's f32 path): for one
denoising call, e_k = TimeMLP(sin_emb(k)), e_s = CondMLP(s), z = [x, e_k, e_s];

* SNN: c = LN(W_in z + b) enters at every SNN timestep (direct coding); the encoding LIF
  turns it into spikes h; each of the M blocks computes S1 = LIF(LN(W1 h + b1)),
  S2 = LIF(LN(W2 S1 + b2)), h <- h + S2; z_bar = mean over the T timesteps of h;
  eps_hat = W_out z_bar + b. With SDLI the state entering the condition MLP at timestep tau
  is s * gate_tau(s), so the condition MLP and the input projection run per timestep.
* ANN: `blocks` Mish layers of width H on z, then the decoder.

LIF: u = beta*v + I, S = 1[u >= u_thr], v = u - u_thr*S (soft reset, v_0 = 0); training
differentiates through time with the surrogate dS/du = (1 + g|u - u_thr|)^-2 and keeps the
gradient through the reset, as the trainer does.

Parameters carry the names `lsdppo export` writes into the `.safetensors` file
(`time.fc1.weight` [out, in], `input_proj.norm.weight` [n], ...), so `load_state` is a
name-by-name copy. Not for the fixed-point path, nor for fine-tuning.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Optional

import torch
from torch import nn
import torch.nn.functional as F


@dataclass
class SdliConfig:
    """SDLI gate settings (docs/METHOD.md section 4); `psi` is the strength used."""

    t_min: float = 1.0
    t_max: float = 3.0
    psi_max: float = 0.2
    kappa: float = 0.9
    eta: float = 1e-6
    inverted: bool = False
    warmup_iters: int = 10


@dataclass
class SdpConfig:
    """The trainer's `SdpConfig` (train/src/sdp/config.rs), as its JSON spells it."""

    obs_dim: int
    action_dim: int
    horizon: int = 4
    k_steps: int = 20
    k_finetune: int = 10
    hidden: int = 256
    blocks: int = 2
    snn_t: int = 3
    time_dim: int = 32
    time_hidden: int = 64
    time_out: int = 32
    cond_hidden: int = 256
    cond_out: int = 64
    lif_beta: float = 0.9
    lif_threshold: float = 1.0
    surrogate: float = 4.0
    ln_eps: float = 1e-5
    sdli: Optional[SdliConfig] = None
    kind: str = "snn"

    @staticmethod
    def from_json(text: str) -> "SdpConfig":
        d = json.loads(text)
        sd = d.pop("sdli", None)
        cfg = SdpConfig(**d)
        cfg.sdli = SdliConfig(**sd) if sd is not None else None
        return cfg

    def chunk_len(self) -> int:
        return self.horizon * self.action_dim


def time_embedding(k: torch.Tensor, dim: int) -> torch.Tensor:
    """DPPO's sinusoidal embedding of integer steps `k` (B,) -> (B, dim), computed in f64
    and rounded to f32 as infer-core's writer and the trainer do."""
    half = dim // 2
    scale = math.log(10000.0) / max(half - 1.0, 1.0)
    freq = torch.exp(-torch.arange(half, dtype=torch.float64) * scale)
    arg = k.to(torch.float64)[:, None] * freq[None, :]
    return torch.cat([torch.sin(arg), torch.cos(arg)], dim=1).to(torch.float32)


def sdli_gate(c: SdliConfig, psi: float, s: torch.Tensor, tau1: float) -> torch.Tensor:
    """s * gate_tau(s) for states `s` (B, obs) at 1-based timestep `tau1`."""
    lo = s.min(dim=1, keepdim=True).values
    hi = s.max(dim=1, keepdim=True).values
    sbar = (s - lo) / (hi - lo + c.eta)
    delay = c.t_min + (c.t_max - c.t_min) * (1.0 - sbar)
    arg = (delay - tau1) / c.kappa if c.inverted else (tau1 - delay) / c.kappa
    return s * ((1.0 - psi) + psi * torch.sigmoid(arg))


class SpikeFn(torch.autograd.Function):
    """Heaviside spike 1[u >= thr] with the surrogate gradient (1 + g|u - thr|)^-2."""

    @staticmethod
    def forward(ctx, u, thr: float, g: float):  # noqa: D401 - autograd signature
        ctx.save_for_backward(u)
        ctx.thr, ctx.g = thr, g
        return (u >= thr).to(u.dtype)

    @staticmethod
    def backward(ctx, grad):
        (u,) = ctx.saved_tensors
        d = 1.0 + ctx.g * (u - ctx.thr).abs()
        return grad / (d * d), None, None


class Sdp(nn.Module):
    """The SDP (kind "snn") or the ANN diffusion MLP (kind "ann") of one `SdpConfig`."""

    def __init__(self, cfg: SdpConfig):
        super().__init__()
        self.cfg = cfg
        c = cfg
        z_in = c.chunk_len() + c.time_out + c.cond_out
        self.layers = nn.ModuleDict()
        self.norms = nn.ModuleDict()
        lin = lambda name, i, o: self.layers.__setitem__(self._key(name), nn.Linear(i, o))  # noqa: E731
        lin("time.fc1", c.time_dim, c.time_hidden)
        lin("time.fc2", c.time_hidden, c.time_out)
        lin("cond.fc1", c.obs_dim, c.cond_hidden)
        lin("cond.fc2", c.cond_hidden, c.cond_out)
        if c.kind == "ann":
            for m in range(c.blocks):
                lin(f"body.fc{m + 1}", z_in if m == 0 else c.hidden, c.hidden)
        else:
            lin("input_proj", z_in, c.hidden)
            self.norms[self._key("input_proj.norm")] = nn.LayerNorm(c.hidden, eps=c.ln_eps)
            for m in range(c.blocks):
                for j in (1, 2):
                    lin(f"block{m}.fc{j}", c.hidden, c.hidden)
                    self.norms[self._key(f"block{m}.fc{j}.norm")] = nn.LayerNorm(c.hidden, eps=c.ln_eps)
        lin("decoder", c.hidden, c.chunk_len())

    # ModuleDict keys may not contain '.', so names are stored with '/' instead.
    @staticmethod
    def _key(name: str) -> str:
        return name.replace(".", "/")

    def _l(self, name: str) -> nn.Linear:
        return self.layers[self._key(name)]

    def _n(self, name: str) -> nn.LayerNorm:
        return self.norms[self._key(name)]

    def tensors(self) -> dict[str, torch.Tensor]:
        """Every parameter under its export name (`time.fc1.weight`, ...)."""
        out = {}
        for key, mod in list(self.layers.items()) + list(self.norms.items()):
            base = key.replace("/", ".")
            out[f"{base}.weight"] = mod.weight
            out[f"{base}.bias"] = mod.bias
        return out

    def load_state(self, tensors: dict[str, torch.Tensor]) -> None:
        """Copies the tensors of a `.safetensors` export (every name must be present and
        no other)."""
        mine = self.tensors()
        missing = sorted(set(mine) - set(tensors))
        extra = sorted(set(tensors) - set(mine))
        if missing or extra:
            raise ValueError(f"tensor names differ: missing {missing}, unexpected {extra}")
        with torch.no_grad():
            for name, p in mine.items():
                t = tensors[name]
                if tuple(t.shape) != tuple(p.shape):
                    raise ValueError(f"{name}: shape {tuple(t.shape)}, expected {tuple(p.shape)}")
                p.copy_(t.to(torch.float32))

    def _lif(self, currents: list[torch.Tensor], record: Optional[list] = None) -> list[torch.Tensor]:
        c = self.cfg
        v = torch.zeros_like(currents[0])
        out = []
        for cur in currents:
            u = c.lif_beta * v + cur
            s = SpikeFn.apply(u, c.lif_threshold, c.surrogate)
            v = u - c.lif_threshold * s
            out.append(s)
        if record is not None:
            record.append(out)
        return out

    def forward(
        self, x: torch.Tensor, k: torch.Tensor, s: torch.Tensor, psi: float = 0.0,
        record: Optional[list] = None,
    ):
        """eps_hat (B, chunk) for noisy chunks `x` (B, chunk) at steps `k` (B,) given
        normalised states `s` (B, obs); `psi` is the SDLI strength (ignored without SDLI).
        With `record` (a list), each LIF layer appends its T spike tensors (B, H), in
        infer-core's order: the encoding LIF, then each block's fc1 and fc2. The network
        runs in the dtype of its parameters (`net.double()` for f64; the time embedding,
        an f32 table in every blob, is widened from f32)."""
        c = self.cfg
        temb = time_embedding(k, c.time_dim).to(x.dtype)
        ek = self._l("time.fc2")(F.mish(self._l("time.fc1")(temb)))

        def cond(state):
            return self._l("cond.fc2")(F.mish(self._l("cond.fc1")(state)))

        if c.kind == "ann":
            h = torch.cat([x, ek, cond(s)], dim=1)
            for m in range(c.blocks):
                h = F.mish(self._l(f"body.fc{m + 1}")(h))
            return self._l("decoder")(h)

        proj, norm = self._l("input_proj"), self._n("input_proj.norm")
        if c.sdli is not None:
            currents = [
                norm(proj(torch.cat([x, ek, cond(sdli_gate(c.sdli, psi, s, tau + 1.0))], dim=1)))
                for tau in range(c.snn_t)
            ]
        else:
            currents = [norm(proj(torch.cat([x, ek, cond(s)], dim=1)))] * c.snn_t
        h = self._lif(currents, record)
        for m in range(c.blocks):
            fc1, n1 = self._l(f"block{m}.fc1"), self._n(f"block{m}.fc1.norm")
            fc2, n2 = self._l(f"block{m}.fc2"), self._n(f"block{m}.fc2.norm")
            s1 = self._lif([n1(fc1(ht)) for ht in h], record)
            s2 = self._lif([n2(fc2(st)) for st in s1], record)
            h = [ht + st for ht, st in zip(h, s2)]
        zbar = torch.stack(h).sum(dim=0) / c.snn_t
        return self._l("decoder")(zbar)


def load_safetensors(path: str) -> Sdp:
    """The network of a `lsdppo export` `.safetensors` file (config from its `sdp_config`
    metadata, every tensor by name)."""
    from safetensors import safe_open

    with safe_open(path, framework="pt") as f:
        meta = f.metadata() or {}
        if "sdp_config" not in meta:
            raise ValueError(f"{path}: no sdp_config metadata (not written by lsdppo export?)")
        # The normalisation ranges travel as tensors beside the weights.
        tensors = {k: f.get_tensor(k) for k in f.keys() if not k.startswith("normalization.")}
    net = Sdp(SdpConfig.from_json(meta["sdp_config"]))
    net.load_state(tensors)
    return net


@dataclass
class Schedule:
    """The DDPM cosine schedule (s = 0.008, beta clipped to [0, 0.999]) and the sampler rows
    (sqrt(1/ab), sqrt(1/ab - 1), mu coefficients of x0 and x_t, noise std) in f64, as
    infer-core's `schedule` computes them; `rows` and `alpha_bar` rounded to f32."""

    k: int
    std_floor: float = 1e-3
    rows: list = field(default_factory=list)
    alpha_bar: list = field(default_factory=list)

    def __post_init__(self):
        s = 0.008
        f = lambda x: math.cos((x + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
        cab = lambda i: f(i / self.k) / f(0.0)  # noqa: E731
        betas = [min(max(1.0 - cab(t + 1) / cab(t), 0.0), 0.999) for t in range(self.k)]
        abar, acc = [], 1.0
        for b in betas:
            acc *= 1.0 - b
            abar.append(acc)
        rows = []
        for t in range(self.k):
            ab, ab_prev, b = abar[t], (1.0 if t == 0 else abar[t - 1]), betas[t]
            a = 1.0 - b
            var = b * (1.0 - ab_prev) / (1.0 - ab)
            std = 0.0 if t == 0 else max(math.sqrt(max(var, 1e-20)), self.std_floor)
            rows.append(
                [
                    math.sqrt(1.0 / ab),
                    math.sqrt(1.0 / ab - 1.0),
                    b * math.sqrt(ab_prev) / (1.0 - ab),
                    (1.0 - ab_prev) * math.sqrt(a) / (1.0 - ab),
                    std,
                ]
            )
        self.rows = torch.tensor(rows, dtype=torch.float64).to(torch.float32)
        self.alpha_bar = torch.tensor(abar, dtype=torch.float64)

    def step(self, t: int, x: torch.Tensor, eps: torch.Tensor, z: Optional[torch.Tensor]):
        """One reverse step from x_t: x0 clipped to [-1, 1], posterior mean, plus std * z."""
        c0, c1, m0, m1, sd = self.rows[t]
        x0 = (c0 * x - c1 * eps).clamp(-1.0, 1.0)
        v = m0 * x0 + m1 * x
        return v if z is None else v + sd * z
