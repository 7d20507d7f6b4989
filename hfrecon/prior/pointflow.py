"""PointFlow-compatible model (Yang et al., ICCV 2019), written from the architecture facts only.

API note (for training code, e.g. flow matching)
------------------------------------------------
Build::

    model = PointFlowModel(zdim=128, dims=(512, 512, 512), num_blocks=1, batch_norm=False)
    PointFlowModel(**model.config())  # rebuilds the same architecture; config() is plain JSON

Constructor arguments (all keyword-friendly; names follow PointFlow's own flags):

- ``zdim``: latent size; ``dims``: hidden widths of the point ODE net (PointFlow "512-512-512").
- ``num_blocks``: point-CNF blocks. Chain = ``[MBN, CNF, MBN, CNF, MBN ...]`` when ``batch_norm``
  else ``[CNF, CNF, ...]`` (PointFlow's layout, so state-dict indices ``point_cnf.chain.i`` match).
- ``batch_norm``: moving batch norm (MBN) between blocks. At inference MBN is the fixed per-axis
  affine map of its running buffers, ``y = (x - mean) / sqrt(var + 1e-4) * exp(weight) + bias``.
  With ``batch_norm=False`` there is no MBN at all: normalise the data with the weights file's
  ``normalisation`` (mean/std) instead; the flow then maps normalised points straight to N(0, I).
- ``latent_dims`` / ``latent_num_blocks`` / ``use_latent_flow``: PointFlow's prior CNF over z
  (context = t only). Off by default; kept for checkpoint compatibility.
- ``deterministic_encoder``: PointNet with one head (``fc1..fc3``) instead of mean/log-variance
  heads (``fc*_m``, ``fc*_v``).
- ``time_length``: initial T; ``train_T``: T = ``sqrt_end_time ** 2`` is a learned parameter.

Velocity field (the CNF dynamics), usable directly as a flow-matching regression target::

    v = model.velocity(t, x, z, block=0)
    # t: float, () or (B,);  x: (B, N, 3) or (B, 3);  z: (B, zdim);  v: like x

Time direction: the DENSITY direction integrates dx/dt = v(t, x, z) from t = 0 (data, after the
first MBN if any) to t = T = ``model.point_cnf.chain[k].end_time`` (Gaussian side). Sampling runs
the same ODE backwards, T -> 0. ``t`` is the raw solver time in [0, T] (not rescaled to [0, 1]),
so a flow-matching path x_t = (1 - t/T) x_0 + (t/T) eps has target velocity (eps - x_0) / T.
The encoder is ``model.encoder`` (``model.encode(x) -> (mean, logvar)``; use the mean as z).

The ODE net is ConcatSquashLinear layers, ``out = (W x + b) * sigmoid(W_g c + b_g) + W_h c``
with context ``c = [t, z]`` in every layer and tanh between layers (not after the last).
``ODENet.forward_with_trace`` also returns the EXACT divergence tr(df/dx) by propagating the three
input tangents forward through the layers (a batched 3x3 Jacobian, no random probe).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import cast

import torch
from torch import nn

MBN_EPS = 1e-4


class PointNetEncoder(nn.Module):
    """PointNet: shared per-point MLP 3-128-128-256-512 with BN, max-pool, MLP head(s) to zdim."""

    def __init__(self, zdim: int, input_dim: int = 3, deterministic: bool = False):
        super().__init__()
        self.zdim, self.deterministic = zdim, deterministic
        widths = [input_dim, 128, 128, 256, 512]
        for i in range(4):
            setattr(self, f"conv{i + 1}", nn.Conv1d(widths[i], widths[i + 1], 1))
            setattr(self, f"bn{i + 1}", nn.BatchNorm1d(widths[i + 1]))
        for suffix in [""] if deterministic else ["_m", "_v"]:
            setattr(self, f"fc1{suffix}", nn.Linear(512, 256))
            setattr(self, f"fc2{suffix}", nn.Linear(256, 128))
            setattr(self, f"fc3{suffix}", nn.Linear(128, zdim))
            setattr(self, f"fc_bn1{suffix}", nn.BatchNorm1d(256))
            setattr(self, f"fc_bn2{suffix}", nn.BatchNorm1d(128))

    def _head(self, h: torch.Tensor, suffix: str) -> torch.Tensor:
        h = torch.relu(getattr(self, f"fc_bn1{suffix}")(getattr(self, f"fc1{suffix}")(h)))
        h = torch.relu(getattr(self, f"fc_bn2{suffix}")(getattr(self, f"fc2{suffix}")(h)))
        return getattr(self, f"fc3{suffix}")(h)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Points (B, N, 3) -> (mean (B, zdim), logvar (B, zdim)); logvar is 0 if deterministic."""
        h = x.transpose(1, 2)
        for i in range(1, 4):
            h = torch.relu(getattr(self, f"bn{i}")(getattr(self, f"conv{i}")(h)))
        h = self.bn4(self.conv4(h)).max(dim=2).values
        if self.deterministic:
            m = self._head(h, "")
            return m, torch.zeros_like(m)
        return self._head(h, "_m"), self._head(h, "_v")


class MovingBatchNorm(nn.Module):
    """PointFlow's moving batch norm, applied with its running buffers (a fixed affine map)."""

    def __init__(self, dim: int):
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(dim))
        self.bias = nn.Parameter(torch.zeros(dim))
        self.register_buffer("step", torch.zeros(1))
        self.register_buffer("running_mean", torch.zeros(dim))
        self.register_buffer("running_var", torch.ones(dim))

    def logdet(self) -> torch.Tensor:
        """log|det dy/dx| of one point, a scalar."""
        return (-0.5 * torch.log(self.running_var + MBN_EPS) + self.weight).sum()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Density direction, x (..., dim) -> y (..., dim)."""
        scale = torch.exp(self.weight) / torch.sqrt(self.running_var + MBN_EPS)
        return (x - self.running_mean) * scale + self.bias

    def inverse(self, y: torch.Tensor) -> torch.Tensor:
        """Sampling direction, y (..., dim) -> x (..., dim)."""
        scale = torch.sqrt(self.running_var + MBN_EPS) * torch.exp(-self.weight)
        return (y - self.bias) * scale + self.running_mean


class ConcatSquashLinear(nn.Module):
    """out = (W x + b) * sigmoid(W_g c + b_g) + W_h c (the hyper-bias has no bias term)."""

    def __init__(self, dim_in: int, dim_out: int, dim_ctx: int):
        super().__init__()
        self._layer = nn.Linear(dim_in, dim_out)
        self._hyper_bias = nn.Linear(dim_ctx, dim_out, bias=False)
        self._hyper_gate = nn.Linear(dim_ctx, dim_out)

    def gate_and_bias(self, c: torch.Tensor, x_dim: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Context (B, C) or (C,) -> gate, bias shaped to broadcast against x of rank x_dim."""
        gate, bias = torch.sigmoid(self._hyper_gate(c)), self._hyper_bias(c)
        if c.dim() == 2 and x_dim == 3:  # one context per shape, many points per shape
            gate, bias = gate.unsqueeze(1), bias.unsqueeze(1)
        return gate, bias

    def forward(self, c: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Context (B, C), x (B, D) or (B, N, D) -> (same leading shape, dim_out)."""
        gate, bias = self.gate_and_bias(c, x.dim())
        return self._layer(x) * gate + bias


class ODENet(nn.Module):
    """ConcatSquashLinear stack dims_in -> hidden... -> dims_in with tanh between layers."""

    def __init__(self, dim: int, hidden: Sequence[int], dim_ctx: int):
        super().__init__()
        widths = [dim, *hidden, dim]
        self.layers = nn.ModuleList(
            ConcatSquashLinear(widths[i], widths[i + 1], dim_ctx) for i in range(len(widths) - 1)
        )

    def forward(self, c: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """Velocity f(c, x), same shape as x."""
        h = x
        for i, layer in enumerate(self.layers):
            h = layer(c, h)
            if i < len(self.layers) - 1:
                h = torch.tanh(h)
        return h

    def forward_with_trace(self, c: torch.Tensor, x: torch.Tensor):
        """Velocity f (M, D) and exact divergence tr(df/dx) (M,) for points x (M, D), context (C,).

        Forward-mode: carry dh/dx (M, D, width) through the layers; for ConcatSquashLinear the
        tangent of (W h + b) * g + W_h c is (W dh) * g, and tanh multiplies it by 1 - tanh^2.
        Without autograd the buffers are updated in place: the same operations in the same order
        as out of place, so the same bits, with less memory traffic (x0.7-0.8 of the time at
        8192 points, docs/dev-notes/issue-18-speed-6.md). With autograd (a likelihood objective)
        every step makes a new tensor, as backward needs the inputs of each product.
        """
        inplace = not torch.is_grad_enabled()

        def mul(u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
            return u.mul_(v) if inplace else u * v

        n = len(self.layers)
        h, dh = x, None
        for i, layer in enumerate(self.layers):
            gate, bias = layer.gate_and_bias(c, 2)
            W = layer._layer.weight  # (out, in)
            a = mul(layer._layer(h), gate)
            a = a.add_(bias) if inplace else a + bias
            if i == n - 1:
                # only the diagonal d out_j / d x_j is needed: sum_j (dh_j . W_j) g_j
                Wg = W * gate.reshape(-1, 1)
                if dh is None:  # a single layer: the Jacobian is W g itself
                    return a, torch.diagonal(Wg).sum().expand(x.shape[0])
                return a, dh.reshape(dh.shape[0], -1) @ Wg.reshape(-1)  # dh is contiguous
            h = torch.tanh(a)
            slope = (1.0 - h * h).unsqueeze(1)
            if dh is None:  # contiguous (the products' bits are layout-free): no copy in @
                dh = (W.t().contiguous().unsqueeze(0) * gate) * slope
            else:
                dh = mul(mul(dh @ W.t(), gate), slope)
        raise RuntimeError("ODENet has no layers")  # unreachable: __init__ makes >= 1 layer


class ODEFunc(nn.Module):
    """Holds the ODE net; context = [t, z] with t first."""

    def __init__(self, diffeq: ODENet):
        super().__init__()
        self.diffeq = diffeq
        self.register_buffer("_num_evals", torch.tensor(0.0))

    @staticmethod
    def context(t, z: torch.Tensor | None, like: torch.Tensor) -> torch.Tensor:
        """[t, z]: t float/()/(B,), z (B, zdim) or (zdim,) or None -> (B, 1+zdim) or (1+zdim,)."""
        t = torch.as_tensor(t, dtype=like.dtype, device=like.device)
        if z is None:
            return t.reshape(-1, 1) if t.dim() == 1 else t.reshape(1)
        if z.dim() == 1:
            return torch.cat([t.reshape(1), z])
        return torch.cat([t.reshape(-1, 1).expand(z.shape[0], 1), z], dim=1)

    def forward(self, t, x: torch.Tensor, z: torch.Tensor | None) -> torch.Tensor:
        """Velocity dx/dt at time t."""
        return self.diffeq(self.context(t, z, x), x)


class CNF(nn.Module):
    """One continuous normalizing flow block; T = sqrt_end_time ** 2."""

    def __init__(self, odefunc: ODEFunc, time_length: float = 0.5, train_T: bool = True):
        super().__init__()
        self.odefunc = odefunc
        self.train_T = train_T
        sqrt_t = torch.tensor(math.sqrt(time_length))
        if train_T:
            self.sqrt_end_time = nn.Parameter(sqrt_t)
        else:
            self.register_buffer("sqrt_end_time", sqrt_t, persistent=False)

    @property
    def end_time(self) -> torch.Tensor:
        """T, the integration length of this block."""
        return self.sqrt_end_time * self.sqrt_end_time


class FlowChain(nn.Module):
    """PointFlow's SequentialFlow: `chain` = [MBN, CNF, MBN, ...] or [CNF, ...]."""

    def __init__(
        self, dim: int, hidden: Sequence[int], dim_ctx: int, num_blocks: int, batch_norm: bool, **kw
    ):
        super().__init__()
        layers: list[nn.Module] = [MovingBatchNorm(dim)] if batch_norm else []
        for _ in range(num_blocks):
            layers.append(CNF(ODEFunc(ODENet(dim, hidden, dim_ctx)), **kw))
            if batch_norm:
                layers.append(MovingBatchNorm(dim))
        self.chain = nn.ModuleList(layers)

    def cnfs(self) -> list[CNF]:
        """The CNF blocks in density order."""
        return [m for m in self.chain if isinstance(m, CNF)]


class PointFlowModel(nn.Module):
    """Encoder + conditional point CNF (+ optional latent CNF); state-dict keys match PointFlow."""

    def __init__(
        self,
        zdim: int = 128,
        dims: Sequence[int] = (512, 512, 512),
        num_blocks: int = 1,
        batch_norm: bool = True,
        latent_dims: Sequence[int] | None = (256, 256),
        latent_num_blocks: int = 1,
        use_latent_flow: bool = False,
        deterministic_encoder: bool = False,
        time_length: float = 0.5,
        train_T: bool = True,
        input_dim: int = 3,
    ):
        super().__init__()
        self._config = dict(
            zdim=int(zdim),
            dims=[int(d) for d in dims],
            num_blocks=int(num_blocks),
            batch_norm=bool(batch_norm),
            latent_dims=None if latent_dims is None else [int(d) for d in latent_dims],
            latent_num_blocks=int(latent_num_blocks),
            use_latent_flow=bool(use_latent_flow),
            deterministic_encoder=bool(deterministic_encoder),
            time_length=float(time_length),
            train_T=bool(train_T),
            input_dim=int(input_dim),
        )
        kw = dict(time_length=time_length, train_T=train_T)
        self.encoder = PointNetEncoder(zdim, input_dim, deterministic_encoder)
        self.point_cnf = FlowChain(input_dim, dims, zdim + 1, num_blocks, batch_norm, **kw)
        if use_latent_flow:
            hidden = latent_dims or ()
            self.latent_cnf = FlowChain(zdim, hidden, 1, latent_num_blocks, batch_norm, **kw)
        else:
            self.latent_cnf = nn.Sequential()  # PointFlow's placeholder: no state-dict keys

    def config(self) -> dict:
        """The constructor kwargs (plain JSON types): `PointFlowModel(**m.config())` rebuilds it."""
        return {k: (list(v) if isinstance(v, list) else v) for k, v in self._config.items()}

    @property
    def zdim(self) -> int:
        return cast(int, self._config["zdim"])  # __init__ stores the int it was given

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Points (B, N, 3) -> (mean, logvar), each (B, zdim)."""
        return self.encoder(x)

    def velocity(self, t, x: torch.Tensor, z: torch.Tensor, block: int = 0) -> torch.Tensor:
        """dx/dt of point-CNF block `block` at raw time t in [0, T]; x (B, N, 3) or (B, 3)."""
        return self.point_cnf.cnfs()[block].odefunc(t, x, z)
