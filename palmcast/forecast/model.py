"""The hand-trajectory model: Transformer encoder-decoder with a per-timestep CVAE head.

Read top to bottom (nanoGPT-style): config -> attention -> blocks -> encoder ->
decoder -> CVAE head -> the model (loss, sampling); checkpoint I/O is palmcast.forecast.checkpoint.

Notation (paper, section "Model" and appendix). f_1: spatial feature tokens of the
first image o_1 (L tokens of C channels); f_g: those of the goal image (last
frame), goal-conditioned variant only. Trajectory h_1..h_T with
h = (x, y, s, tx, ty, α, β, γ); delta actions a_t = h_t ⊖ h_{t-1}, t = 2..T
(palmcast.geometry.deltas).

**The start pose.** The paper leaves open whether h_1 is predicted. At
deployment the robot's image has no hand in it, so the model must say where the
interaction starts: we make h_1 the first "action" of the same autoregressive
CVAE. Step 1 decodes u_1 = h_1 (absolute) from a learned begin token; steps
t = 2..T decode u_t = a_t from the previous u_{t-1}. The start is thus sampled
like the deltas, so several plausible start points (two handles) stay distinct
instead of being averaged. Each u_t is standardised with training-set statistics
(one mean/std for h_1, with its scale as log s, one for the deltas) kept as buffers in the checkpoint.

**Loss.** Per step t (masked where the label is missing):
    L = Σ_t [ ||u_t - û_t||² + β · KL( N(μ_t, σ_t²) || N(0, I) ) ]
The paper prints "reconstruction − KL"; the CVAE objective (the negative ELBO
that is minimised) *adds* the KL term. With a minus sign the encoder would be
rewarded for moving the posterior away from the prior that sampling uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from palmcast.config import strict_from_dict
from palmcast.errors import PalmcastError
from palmcast.geometry.deltas import from_deltas


class ModelError(PalmcastError, ValueError):
    """A model config, input or checkpoint that cannot be used; the message says what is valid."""


@dataclass
class ModelConfig:
    token_dim: int  # C, channels of a feature token
    num_tokens: int  # L, tokens per image
    horizon: int = 7  # T, poses per trajectory (h_1 .. h_T over 2 s)
    pose_dim: int = 8  # (x, y, s, tx, ty, α, β, γ)
    d_model: int = 128
    n_heads: int = 4
    n_enc_layers: int = 2
    n_dec_layers: int = 2
    mlp_ratio: int = 4
    dropout: float = 0.0
    latent_dim: int = 16  # z of the CVAE head
    cvae_hidden: int = 256  # width of its 2-layer MLPs
    beta: float = 0.1  # KL weight
    free_bits: float = 0.0  # nats per latent dim and step below which the KL is not penalised (0: off)
    # weight of each pose dim in the reconstruction (None: all 1); e.g. 1 for (x, y) and less for the
    # noisy scale/translation/rotation labels so that they do not take the latent's capacity
    recon_weights: list[float] | None = None
    # the posterior at step t sees u_t .. u_T (the rest of the trajectory), not only u_t, so z_t can
    # carry where the motion is going and samples stay coherent over steps
    posterior_future: bool = False
    goal: bool = False  # goal-conditioned: the encoder also sees f_g
    image: bool = True  # false: a blind ablation, the tokens' content never reaches the model (only its priors)
    temperature: float = 1.0  # τ: prior samples z ~ N(0, τ² I) (sampling only; palmcast.forecast.temperature)
    # [start, stop): the token channels the encoder reads (None: all). The world backbone's part and kind
    # probabilities alone (train.model.tokens: maps) are a low-capacity cue that the robot's views show too
    token_channels: list[int] | None = None
    # a pointing head for the start: h_1's (x, y) = the CVAE's step-1 output plus a soft-argmax over the
    # first image's token cells (a linear score per token), in the canvas's (x, y); needs token_grid (rows, cols)
    pointer: bool = False
    token_grid: list[int] | None = None

    def __post_init__(self) -> None:
        positive = ("token_dim", "num_tokens", "horizon", "pose_dim", "d_model", "n_heads",
                    "n_enc_layers", "n_dec_layers", "mlp_ratio", "latent_dim", "cvae_hidden")
        for name in positive:
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ModelError(f"ModelConfig.{name}={v!r}: must be a positive int")
        if self.horizon < 2:
            raise ModelError(f"ModelConfig.horizon={self.horizon}: must be >= 2 (h_1 and at least one delta)")
        if self.d_model % self.n_heads:
            raise ModelError(f"ModelConfig.d_model={self.d_model} is not divisible by n_heads={self.n_heads}")
        if not 0.0 <= float(self.dropout) < 1.0:
            raise ModelError(f"ModelConfig.dropout={self.dropout!r}: must be in [0, 1)")
        if float(self.beta) < 0:
            raise ModelError(f"ModelConfig.beta={self.beta!r}: must be >= 0")
        if float(self.free_bits) < 0:
            raise ModelError(f"ModelConfig.free_bits={self.free_bits!r}: must be >= 0")
        if self.recon_weights is not None:
            w = list(self.recon_weights)
            if len(w) != self.pose_dim or not all(isinstance(x, (int, float)) and x >= 0 for x in w) or not any(w):
                raise ModelError(f"ModelConfig.recon_weights={self.recon_weights!r}: must be {self.pose_dim} "
                                 "non-negative numbers, not all 0 (or null)")
            self.recon_weights = [float(x) for x in w]
        if isinstance(self.temperature, bool) or not isinstance(self.temperature, (int, float)) \
                or not 0 < float(self.temperature) < 100:
            raise ModelError(f"ModelConfig.temperature={self.temperature!r}: must be a number in (0, 100)")
        self.temperature = float(self.temperature)
        if not isinstance(self.goal, bool):
            raise ModelError(f"ModelConfig.goal={self.goal!r}: must be true or false")
        if not isinstance(self.image, bool):
            raise ModelError(f"ModelConfig.image={self.image!r}: must be true or false")
        if self.token_channels is not None:
            c = list(self.token_channels)
            if len(c) != 2 or not all(isinstance(v, int) for v in c) or not 0 <= c[0] < c[1] <= self.token_dim:
                raise ModelError(f"ModelConfig.token_channels={self.token_channels!r}: must be [start, stop) "
                                 f"within the {self.token_dim} token channels")
            self.token_channels = c
        if self.pointer:
            g = list(self.token_grid or [])
            if len(g) != 2 or g[0] * g[1] != self.num_tokens:
                raise ModelError(f"ModelConfig.token_grid={self.token_grid!r}: the pointer needs the token grid "
                                 f"[rows, cols] of the {self.num_tokens} tokens")
            if not self.image:
                raise ModelError("ModelConfig.pointer: a blind model (image: false) cannot point at the image")
            self.token_grid = g

    def channels(self) -> slice:
        """The token channels the encoder reads."""
        return slice(*self.token_channels) if self.token_channels is not None else slice(0, self.token_dim)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ModelConfig:
        return strict_from_dict(cls, d, ModelError, "model config keys")


# ------------------------------------------------------------------------- building blocks


class Attention(nn.Module):
    """Multi-head attention; self-attention when ``kv`` is None, cross-attention otherwise."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.n_heads = cfg.n_heads
        self.q = nn.Linear(cfg.d_model, cfg.d_model)
        self.kv = nn.Linear(cfg.d_model, 2 * cfg.d_model)
        self.proj = nn.Linear(cfg.d_model, cfg.d_model)
        self.dropout = cfg.dropout

    def forward(self, x: torch.Tensor, kv: torch.Tensor | None = None, causal: bool = False) -> torch.Tensor:
        B, T, D = x.shape
        src = x if kv is None else kv
        S = src.shape[1]
        hs = D // self.n_heads
        q = self.q(x).view(B, T, self.n_heads, hs).transpose(1, 2)  # (B, nh, T, hs)
        k, v = self.kv(src).split(D, dim=2)
        k = k.view(B, S, self.n_heads, hs).transpose(1, 2)  # (B, nh, S, hs)
        v = v.view(B, S, self.n_heads, hs).transpose(1, 2)  # (B, nh, S, hs)
        y = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.dropout if self.training else 0.0, is_causal=causal
        )  # (B, nh, T, hs)
        y = y.transpose(1, 2).contiguous().view(B, T, D)  # (B, T, D)
        return F.dropout(self.proj(y), self.dropout, self.training)


class MLP(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.fc = nn.Linear(cfg.d_model, cfg.mlp_ratio * cfg.d_model)
        self.proj = nn.Linear(cfg.mlp_ratio * cfg.d_model, cfg.d_model)
        self.dropout = cfg.dropout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.dropout(self.proj(F.gelu(self.fc(x))), self.dropout, self.training)


class Block(nn.Module):
    """Pre-LayerNorm block: self-attention, optional cross-attention to ``memory``, MLP."""

    def __init__(self, cfg: ModelConfig, cross: bool, causal: bool):
        super().__init__()
        self.causal = causal
        self.ln1 = nn.LayerNorm(cfg.d_model)
        self.attn = Attention(cfg)
        self.ln_x = nn.LayerNorm(cfg.d_model) if cross else None
        self.cross = Attention(cfg) if cross else None
        self.ln2 = nn.LayerNorm(cfg.d_model)
        self.mlp = MLP(cfg)

    def forward(self, x: torch.Tensor, memory: torch.Tensor | None = None) -> torch.Tensor:
        x = x + self.attn(self.ln1(x), causal=self.causal)
        if self.cross is not None:
            x = x + self.cross(self.ln_x(x), kv=memory)
        return x + self.mlp(self.ln2(x))


# ---------------------------------------------------------------------- encoder and decoder


class Encoder(nn.Module):
    """E: self-attention over f_1 tokens (and f_g tokens, told apart by a type embedding)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        # per-channel standardisation of the frozen features, fitted on training tokens
        # (a LayerNorm over channels would erase each token's magnitude, i.e. where things are)
        self.sel = cfg.channels()
        width = self.sel.stop - self.sel.start
        self.register_buffer("token_mean", torch.zeros(width))
        self.register_buffer("token_std", torch.ones(width))
        self.proj = nn.Linear(width, cfg.d_model)
        self.image = cfg.image
        self.pos = nn.Parameter(torch.zeros(cfg.num_tokens, cfg.d_model))  # spatial position
        self.kind = nn.Parameter(torch.zeros(2, cfg.d_model))  # 0: first image, 1: goal image
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(cfg, cross=False, causal=False) for _ in range(cfg.n_enc_layers))
        self.ln_f = nn.LayerNorm(cfg.d_model)
        # position must be legible from the first step: where things are is what the model predicts
        nn.init.normal_(self.pos, std=1.0)
        nn.init.normal_(self.kind, std=1.0)

    def embed(self, tokens: torch.Tensor, kind: int) -> torch.Tensor:
        if not self.image:  # blind: every image embeds alike, so the model learns the marginal over clips
            return (self.pos + self.kind[kind]).expand(tokens.shape[0], -1, -1)  # (B, L, D)
        x = tokens[..., self.sel]
        return self.proj((x - self.token_mean) / self.token_std) + self.pos + self.kind[kind]  # (B, L, D)

    def forward(self, first: torch.Tensor, goal: torch.Tensor | None) -> torch.Tensor:
        x = self.embed(first, 0)  # (B, L, D)
        if goal is not None:
            x = torch.cat([x, self.embed(goal, 1)], dim=1)  # (B, 2L, D)
        x = self.drop(x)
        for blk in self.blocks:
            x = blk(x)
        return self.ln_f(x)  # z^e: (B, L or 2L, D)


class Decoder(nn.Module):
    """D: causal self-attention over [BOS, u_1 .. u_{T-1}], cross-attention to z^e -> z^d_1..z^d_T."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.bos = nn.Parameter(torch.zeros(1, 1, cfg.d_model))
        self.act = nn.Linear(cfg.pose_dim, cfg.d_model)
        self.pos = nn.Parameter(torch.zeros(cfg.horizon, cfg.d_model))  # step t
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList(Block(cfg, cross=True, causal=True) for _ in range(cfg.n_dec_layers))
        self.ln_f = nn.LayerNorm(cfg.d_model)
        nn.init.normal_(self.bos, std=0.02)
        nn.init.normal_(self.pos, std=0.02)

    def forward(self, prev: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        """prev: (B, t-1, P) previous standardised actions (t-1 may be 0) -> z^d: (B, t, D)."""
        B, n, _ = prev.shape
        x = torch.cat([self.bos.expand(B, 1, -1), self.act(prev)], dim=1)  # (B, t, D)
        x = self.drop(x + self.pos[: n + 1])
        for blk in self.blocks:
            x = blk(x, memory)
        return self.ln_f(x)


def _mlp2(cin: int, hidden: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cin, hidden), nn.GELU(), nn.Linear(hidden, cout))


class CVAEHead(nn.Module):
    """Per-timestep CVAE: q(z | z^d_t, u_t) = N(μ_t, σ_t²) and p(u_t | z, z^d_t); prior N(0, I)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.latent_dim = cfg.latent_dim
        q_in = cfg.pose_dim * (cfg.horizon if cfg.posterior_future else 1)
        self.enc = _mlp2(cfg.d_model + q_in, cfg.cvae_hidden, 2 * cfg.latent_dim)
        self.dec = _mlp2(cfg.d_model + cfg.latent_dim, cfg.cvae_hidden, cfg.pose_dim)

    def posterior(self, zd: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(…, D), (…, P) (or (…, T·P) with posterior_future) -> μ, log σ²: (…, Z) each."""
        mu, logvar = self.enc(torch.cat([zd, u], dim=-1)).float().chunk(2, dim=-1)  # float32 under bf16 autocast
        return mu, logvar.clamp(-12.0, 8.0)

    def decode(self, z: torch.Tensor, zd: torch.Tensor) -> torch.Tensor:
        """(…, Z), (…, D) -> û: (…, P)."""
        return self.dec(torch.cat([z, zd], dim=-1)).float()  # the loss and the samples in float32 under autocast


# ------------------------------------------------------------------------------- the model


def _log_scale(h):
    """The start pose with its scale s replaced by log s (so sampled scales stay positive)."""
    if isinstance(h, torch.Tensor):
        return torch.cat([h[..., :2], h[..., 2:3].clamp_min(1e-6).log(), h[..., 3:]], dim=-1)
    return np.concatenate([h[..., :2], np.log(np.maximum(h[..., 2:3], 1e-6)), h[..., 3:]], axis=-1)


class TrajectoryModel(nn.Module):
    """Predicts palm trajectories (T, 8) from first-image (and goal-image) feature tokens."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg)
        self.decoder = Decoder(cfg)
        self.head = CVAEHead(cfg)
        if cfg.pointer:
            rows, cols = cfg.token_grid  # type: ignore[misc]
            yy, xx = torch.meshgrid((torch.arange(rows) + 0.5) / rows, (torch.arange(cols) + 0.5) / cols, indexing="ij")
            self.register_buffer("cell_xy", torch.stack([xx.flatten(), yy.flatten()], 1))  # (L, 2) canvas x, y
            self.point = nn.Linear(cfg.channels().stop - cfg.channels().start, 1)
            nn.init.zeros_(self.point.weight)  # starts as the mean cell: the CVAE's residual carries it at first
            nn.init.zeros_(self.point.bias)
        P = cfg.pose_dim
        # standardisation of u_1 = h_1 and of u_t = a_t (t >= 2), set from training data
        self.register_buffer("start_mean", torch.zeros(P))
        self.register_buffer("start_std", torch.ones(P))
        self.register_buffer("delta_mean", torch.zeros(P))
        self.register_buffer("delta_std", torch.ones(P))

    def set_normalizer(self, h1: np.ndarray, deltas: np.ndarray, mask: np.ndarray, tokens: np.ndarray) -> None:
        """Fit the standardisations on training data: h1 (N, P), deltas (N, T-1, P), mask (N, T), tokens (N, L, C)."""
        sel = self.cfg.channels()
        flat = np.asarray(tokens[..., sel], np.float64).reshape(-1, sel.stop - sel.start)  # (N*L, C')
        self.encoder.token_mean.copy_(torch.as_tensor(flat.mean(0), dtype=torch.float32))
        self.encoder.token_std.copy_(torch.as_tensor(np.maximum(flat.std(0), 1e-3), dtype=torch.float32))
        s = _log_scale(np.asarray(h1, np.float64)[mask[:, 0]])
        d = deltas[mask[:, 1:]]
        for name, arr in (("start", s), ("delta", d)):
            if len(arr) == 0:
                raise ModelError(f"no valid {name} labels to fit the normaliser on")
            mean = arr.mean(0)
            std = np.maximum(arr.std(0), 1e-4)
            getattr(self, f"{name}_mean").copy_(torch.as_tensor(mean, dtype=torch.float32))
            getattr(self, f"{name}_std").copy_(torch.as_tensor(std, dtype=torch.float32))

    def standardise(self, h1: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
        """h1 (B, P), deltas (B, T-1, P) -> u (B, T, P)."""
        u1 = (_log_scale(h1) - self.start_mean) / self.start_std
        ud = (deltas - self.delta_mean) / self.delta_std
        return torch.cat([u1[:, None], ud], dim=1)

    def unstandardise(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """u (B, T, P) -> h1 (B, P), deltas (B, T-1, P)."""
        h1 = u[:, 0] * self.start_std + self.start_mean
        h1 = torch.cat([h1[:, :2], h1[:, 2:3].exp(), h1[:, 3:]], dim=1)  # log s -> s > 0
        return h1, u[:, 1:] * self.delta_std + self.delta_mean

    def pointer_start(self, first: torch.Tensor) -> torch.Tensor:
        """(B, P) standardised offset of u_1 from the pointing head ((x, y) only; zeros without a pointer)."""
        out = torch.zeros(first.shape[0], self.cfg.pose_dim, device=first.device, dtype=first.dtype)
        if not self.cfg.pointer:
            return out
        enc = self.encoder
        x = (first[..., enc.sel] - enc.token_mean) / enc.token_std  # (B, L, C')
        w = self.point(x)[..., 0].softmax(-1)  # (B, L)
        xy = w @ self.cell_xy  # (B, 2)
        out[:, :2] = (xy - self.start_mean[:2]) / self.start_std[:2]
        return out

    def _check_tokens(self, first: torch.Tensor, goal: torch.Tensor | None) -> None:
        want = (self.cfg.num_tokens, self.cfg.token_dim)
        if first.ndim != 3 or tuple(first.shape[1:]) != want:
            raise ModelError(f"first tokens must be (B, {want[0]}, {want[1]}), got {tuple(first.shape)}")
        if self.cfg.goal and (goal is None or tuple(goal.shape) != tuple(first.shape)):
            raise ModelError(f"goal-conditioned model needs goal tokens shaped like first {tuple(first.shape)}")

    def posterior_input(self, u: torch.Tensor) -> torch.Tensor:
        """What q(z_t | z^d_t, ·) reads of u (B, T, P): u_t, or with posterior_future u_t .. u_T
        zero-padded to (B, T, T·P)."""
        if not self.cfg.posterior_future:
            return u
        T = u.shape[1]
        padded = torch.cat([u, torch.zeros_like(u)[:, : T - 1]], dim=1)  # (B, 2T-1, P)
        return torch.stack([padded[:, t : t + T].flatten(1) for t in range(T)], dim=1)

    def forward(
        self, first: torch.Tensor, goal: torch.Tensor | None, u: torch.Tensor, mask: torch.Tensor
    ) -> dict[str, torch.Tensor]:
        """Teacher-forced loss. first/goal: (B, L, C); u: (B, T, P) standardised; mask: (B, T) bool.

        Returns loss (scalar, mean over the batch), recon and kl (batch means, summed over steps).
        """
        self._check_tokens(first, goal)
        u = torch.where(mask[..., None], u, torch.zeros_like(u))  # missing labels -> the mean
        ze = self.encoder(first, goal if self.cfg.goal else None)  # (B, S, D)
        zd = self.decoder(u[:, :-1], ze)  # (B, T, D)
        mu, logvar = self.head.posterior(zd, self.posterior_input(u))  # (B, T, Z) each
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar)  # reparameterisation
        u_hat = self.head.decode(z, zd)  # (B, T, P)
        if self.cfg.pointer:
            u_hat = torch.cat([u_hat[:, :1] + self.pointer_start(first)[:, None], u_hat[:, 1:]], dim=1)
        m = mask.float()
        err = (u_hat - u) ** 2  # (B, T, P)
        if self.cfg.recon_weights is not None:
            err = err * torch.tensor(self.cfg.recon_weights, dtype=err.dtype, device=err.device)
        recon = (err.sum(-1) * m).sum(1)  # (B,)
        kl_elem = 0.5 * (mu**2 + logvar.exp() - 1.0 - logvar)  # (B, T, Z)
        kl = (kl_elem.sum(-1) * m).sum(1)  # (B,)
        if self.cfg.free_bits > 0:
            kl_dim = kl_elem * m[..., None]  # (B, T, Z)
            # free bits (Kingma et al. 2016): each latent dim's batch-mean KL per step is only
            # penalised above free_bits nats, so the KL cannot switch the latent off
            n = m.sum(0)  # (T,) labelled clips per step
            per = kl_dim.sum(0) / n.clamp_min(1.0)[:, None]  # (T, Z)
            kl_term = (per.clamp_min(self.cfg.free_bits) * n[:, None]).sum() / len(m)  # = kl.mean() if unclamped
            loss = recon.mean() + self.cfg.beta * kl_term
        else:
            loss = (recon + self.cfg.beta * kl).mean()  # + beta*KL: the CVAE objective (paper prints "-")
        return {"loss": loss, "recon": recon.mean(), "kl": kl.mean()}

    @torch.no_grad()
    def sample_batch(
        self, first: np.ndarray, goal: np.ndarray | None = None, num_samples: int = 20, seed: int = 0,
        temperature: float | None = None,
    ) -> np.ndarray:
        """K trajectories per image from the prior N(0, τ² I), feeding back its own predictions.

        first/goal: (N, L, C) tokens; τ = ``temperature``, else the config's. Returns (N, K, T, 8)
        float64 absolute poses. Computed on the model's device; the prior's draws come from a CPU
        generator, so every device samples the same z for the same seed.
        """
        tau = float(self.cfg.temperature if temperature is None else temperature)
        if num_samples < 1:
            raise ModelError(f"num_samples={num_samples}: must be >= 1")
        was_training = self.training
        self.eval()
        f = torch.as_tensor(np.asarray(first), dtype=torch.float32)
        g = torch.as_tensor(np.asarray(goal), dtype=torch.float32) if goal is not None else None
        self._check_tokens(f, g)
        N, K, T, P = f.shape[0], num_samples, self.cfg.horizon, self.cfg.pose_dim
        dev = self.start_mean.device
        gen = torch.Generator().manual_seed(int(seed))
        chunk = max(1, 1024 // K)  # images per pass: bounded memory, the same draws for the same call
        parts = []
        for s in range(0, N, chunk):
            fs = f[s : s + chunk].to(dev)
            gs = g[s : s + chunk].to(dev) if (g is not None and self.cfg.goal) else None
            ze = self.encoder(fs, gs).repeat_interleave(K, dim=0)  # (n*K, S, D)
            ptr = self.pointer_start(fs).repeat_interleave(K, dim=0)  # (n*K, P): zeros without a pointer
            u = torch.zeros(ze.shape[0], 0, P, device=dev)
            for _t in range(T):
                zd = self.decoder(u, ze)[:, -1]  # (n*K, D): z^d_t
                z = (tau * torch.randn(ze.shape[0], self.cfg.latent_dim, generator=gen)).to(dev)  # prior N(0, τ² I)
                step = self.head.decode(z, zd) + (ptr if _t == 0 else 0.0)
                u = torch.cat([u, step[:, None]], dim=1)  # (n*K, t+1, P)
            parts.append(u)
        h1, deltas = self.unstandardise(torch.cat(parts, 0))
        self.train(was_training)
        traj = from_deltas(h1.double().cpu().numpy(), deltas.double().cpu().numpy())  # (N*K, T, P)
        return traj.reshape(N, K, T, P)

    def sample(
        self, first_tokens: np.ndarray, goal_tokens: np.ndarray | None = None, num_samples: int = 20, seed: int = 0
    ) -> np.ndarray:
        """K trajectories for one image: first_tokens (L, C) or (1, L, C) -> (K, T, 8)."""
        f = np.asarray(first_tokens)
        g = None if goal_tokens is None else np.asarray(goal_tokens)
        if f.ndim == 2:
            f = f[None]
            g = None if g is None else g[None]
        if f.shape[0] != 1:
            raise ModelError(f"sample() takes one image's tokens, got {f.shape}; use sample_batch for many")
        return self.sample_batch(f, g, num_samples, seed)[0]

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())


__all__ = ["ModelConfig", "ModelError", "TrajectoryModel"]
