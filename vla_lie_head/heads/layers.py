"""Network blocks shared by the heads: OFT's MLP-ResNet and the chunk denoiser of the score heads.

The MLP-ResNet reproduces the *layer list* of OpenVLA-OFT's ``MLPResNet`` (so that with OpenVLA-7B
dimensions the L1 head has exactly OFT's parameter count):
``LayerNorm(in) -> Linear(in, hidden) -> ReLU -> num_blocks x [x + ReLU(Linear(LayerNorm(x)))] ->
LayerNorm(hidden) -> Linear(hidden, out)``.

The chunk denoiser is the score heads' network. It splits into ``encode`` (features -> per-step
conditioning, run once per chunk) and ``forward`` (one denoising evaluation on the cached conditioning),
so that the K-step sampling loop never touches the wide ``F``-dimensional features again. Its blocks take
the conditioning either ``add``-ed to the tokens (one sum at the input) or through ``adaln`` (every block's
LayerNorms scaled and shifted, and its branches gated, by a linear map of the token's own conditioning and
noise embedding: DiT's adaptive LayerNorm, applied per token).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class MLPResNetBlock(nn.Module):
    """Pre-LayerNorm residual block: ``x + ReLU(Linear(LayerNorm(x)))`` (OFT's block, one linear).

    The layers sit in ``ffn`` (LayerNorm, Linear, ReLU), so the tensor names are OFT's
    (``ffn.0`` = LayerNorm, ``ffn.1`` = Linear) and OFT's ``action_head`` files load by name.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.ffn = nn.Sequential(nn.LayerNorm(dim), nn.Linear(dim, dim), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.ffn(x)


class MLPResNet(nn.Module):
    """OFT's MLP-ResNet with OFT's attribute names (``layer_norm1, fc1, mlp_resnet_blocks, layer_norm2, fc2``)."""

    def __init__(self, num_blocks: int, input_dim: int, hidden_dim: int, output_dim: int) -> None:
        super().__init__()
        self.layer_norm1 = nn.LayerNorm(input_dim)
        self.fc1 = nn.Linear(input_dim, hidden_dim)
        self.relu = nn.ReLU()
        self.mlp_resnet_blocks = nn.ModuleList(MLPResNetBlock(hidden_dim) for _ in range(num_blocks))
        self.layer_norm2 = nn.LayerNorm(hidden_dim)
        self.fc2 = nn.Linear(hidden_dim, output_dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.relu(self.fc1(self.layer_norm1(x)))
        for block in self.mlp_resnet_blocks:
            x = block(x)
        return self.fc2(self.layer_norm2(x))


class FourierEmbedding(nn.Module):
    """Fixed sinusoidal embedding of a scalar noise level (geometric frequencies 1 .. 100 rad per unit).

    The score heads feed ``c_noise = log(s) / 4``, which spans about 1.6 units over the default noise
    range; these frequencies resolve that range finely without aliasing.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        if dim < 2 or dim % 2:
            raise ValueError(f"FourierEmbedding: dim must be an even number >= 2, got {dim}")
        half = dim // 2
        freqs = torch.exp(torch.arange(half, dtype=torch.float64) * (math.log(100.0) / max(half - 1, 1)))
        self.register_buffer("freqs", freqs.float(), persistent=False)

    def forward(self, c: torch.Tensor) -> torch.Tensor:
        angles = c.float()[..., None] * self.freqs
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


CONDITIONINGS = ("add", "adaln")


class AdaLNBlock(nn.Module):
    """Pre-LN transformer block whose LayerNorms and residual branches are modulated by a conditioning vector.

    Why: a denoiser's answer is a *product* of its inputs -- the predicted noise is ``(x_t - x0(c)) / s``,
    the conditioned clean state's offset divided by the noise level -- and additive conditioning leaves
    every product to the MLPs, which learn it slowly (issue 20: on the study's ``delta`` task the additive
    denoiser's clean estimates stayed 3-5x the exact denoiser's error at s = 0.2-0.7 after 4000 steps).
    Scale, shift and gate ``(1 + g)`` come from ``Linear(SiLU(c))`` per token, initialised at zero, so at
    initialisation the block is a plain pre-LN block without affine LayerNorm parameters.
    """

    def __init__(self, width: int, num_attention_heads: int, mlp_ratio: float) -> None:
        super().__init__()
        hidden = int(round(mlp_ratio * width))
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False)
        self.attn = nn.MultiheadAttention(width, num_attention_heads, dropout=0.0, batch_first=True)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))
        self.modulation = nn.Linear(width, 6 * width)
        nn.init.zeros_(self.modulation.weight)
        nn.init.zeros_(self.modulation.bias)

    def forward(self, x: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
        """``x, c (B, H, W)``: tokens and their conditioning."""
        scale1, shift1, gate1, scale2, shift2, gate2 = self.modulation(nn.functional.silu(c)).chunk(6, dim=-1)
        h = self.norm1(x) * (1 + scale1) + shift1
        x = x + (1 + gate1) * self.attn(h, h, h, need_weights=False)[0]
        h = self.norm2(x) * (1 + scale2) + shift2
        return x + (1 + gate2) * self.mlp(h)


class ChunkDenoiser(nn.Module):
    """Predicts the noise ``z_hat (B, H, 6)`` of a noisy chunk from cached features and the noise level.

    Tokens (one per chunk step) = projected features + embedded noisy step + noise-level embedding +
    step position; a few pre-LN transformer blocks mix the H steps (so the denoiser models the chunk
    jointly), with ``adaln`` each modulated by its token's conditioning (features + position + noise
    embedding); a zero-initialised ``Linear(W, 6)`` reads out the noise (z_hat = 0 at initialisation).
    """

    def __init__(
        self,
        feature_dim: int,
        chunk_size: int,
        width: int,
        num_layers: int,
        num_attention_heads: int,
        mlp_ratio: float,
        noise_embedding_dim: int,
        twist_dim: int = 6,
        input_dim: int | None = None,
        conditioning: str = "add",
    ) -> None:
        """``twist_dim``: the predicted noise's width (the state's); ``input_dim``: the noisy input's width
        (None: the same; 12 for the continuous pose embedding); ``conditioning``: ``add`` (the conditioning
        and noise embedding summed into the tokens once) | ``adaln`` (and modulating every block,
        :class:`AdaLNBlock`)."""
        super().__init__()
        if conditioning not in CONDITIONINGS:
            raise ValueError(f"ChunkDenoiser: conditioning must be one of {list(CONDITIONINGS)}, got {conditioning!r}")
        self.conditioning = conditioning
        self.feature_proj = nn.Sequential(nn.LayerNorm(feature_dim), nn.Linear(feature_dim, width))
        self.step_in = nn.Linear(twist_dim if input_dim is None else input_dim, width)
        self.noise_fourier = FourierEmbedding(noise_embedding_dim)
        self.noise_embed = nn.Sequential(nn.Linear(noise_embedding_dim, width), nn.SiLU(), nn.Linear(width, width))
        self.position = nn.Parameter(torch.zeros(chunk_size, width))
        nn.init.normal_(self.position, std=0.02)
        if conditioning == "adaln":
            self.blocks = nn.ModuleList(AdaLNBlock(width, num_attention_heads, mlp_ratio) for _ in range(num_layers))
        else:
            self.mixer = self._additive_mixer(width, num_layers, num_attention_heads, mlp_ratio)
        self.norm_out = nn.LayerNorm(width)
        self.out = nn.Linear(width, twist_dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    @staticmethod
    def _additive_mixer(width: int, num_layers: int, num_attention_heads: int, mlp_ratio: float) -> nn.Module:
        layer = nn.TransformerEncoderLayer(
            d_model=width,
            nhead=num_attention_heads,
            dim_feedforward=int(round(mlp_ratio * width)),
            dropout=0.0,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        return nn.TransformerEncoder(layer, num_layers=num_layers, enable_nested_tensor=False)

    def encode(self, features: torch.Tensor) -> torch.Tensor:
        """Per-step conditioning ``(B, H, W)``: computed once per chunk, reused by every denoising step."""
        return self.feature_proj(features) + self.position

    def forward(self, cond: torch.Tensor, x_in: torch.Tensor, c_noise: torch.Tensor) -> torch.Tensor:
        """``cond (B, H, W)`` from :meth:`encode`, standardized noisy chunk ``x_in (B, H, 6)``, ``c_noise (B,)``."""
        dtype = cond.dtype
        noise = self.noise_embed(self.noise_fourier(c_noise).to(dtype))
        if self.conditioning == "add":
            tokens = cond + self.step_in(x_in.to(dtype)) + noise[:, None, :]
            return self.out(self.norm_out(self.mixer(tokens)))
        c = cond + noise[:, None, :]
        tokens = c + self.step_in(x_in.to(dtype))
        for block in self.blocks:
            tokens = block(tokens, c)
        return self.out(self.norm_out(tokens))
