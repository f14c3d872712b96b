"""Network blocks shared by the heads: OFT's MLP-ResNet and the chunk denoiser of the score heads.

The MLP-ResNet reproduces the *layer list* of OpenVLA-OFT's ``MLPResNet`` (so that with OpenVLA-7B
dimensions the L1 head has exactly OFT's parameter count):
``LayerNorm(in) -> Linear(in, hidden) -> ReLU -> num_blocks x [x + ReLU(Linear(LayerNorm(x)))] ->
LayerNorm(hidden) -> Linear(hidden, out)``.

The chunk denoiser is the score heads' network. It splits into ``encode`` (features -> per-step
conditioning, run once per chunk) and ``forward`` (one denoising evaluation on the cached conditioning),
so that the K-step sampling loop never touches the wide ``F``-dimensional features again.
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


class ChunkDenoiser(nn.Module):
    """Predicts the noise ``z_hat (B, H, 6)`` of a noisy chunk from cached features and the noise level.

    Tokens (one per chunk step) = projected features + embedded noisy step + noise-level embedding +
    step position; a few pre-LN transformer-encoder layers mix the H steps (so the denoiser models the
    chunk jointly); a zero-initialised ``Linear(W, 6)`` reads out the noise (z_hat = 0 at initialisation).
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
    ) -> None:
        """``twist_dim``: the predicted noise's width (the state's); ``input_dim``: the noisy input's width
        (None: the same; 12 for the continuous pose embedding)."""
        super().__init__()
        self.feature_proj = nn.Sequential(nn.LayerNorm(feature_dim), nn.Linear(feature_dim, width))
        self.step_in = nn.Linear(twist_dim if input_dim is None else input_dim, width)
        self.noise_fourier = FourierEmbedding(noise_embedding_dim)
        self.noise_embed = nn.Sequential(nn.Linear(noise_embedding_dim, width), nn.SiLU(), nn.Linear(width, width))
        self.position = nn.Parameter(torch.zeros(chunk_size, width))
        nn.init.normal_(self.position, std=0.02)
        layer = nn.TransformerEncoderLayer(
            d_model=width,
            nhead=num_attention_heads,
            dim_feedforward=int(round(mlp_ratio * width)),
            dropout=0.0,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.mixer = nn.TransformerEncoder(layer, num_layers=num_layers, enable_nested_tensor=False)
        self.norm_out = nn.LayerNorm(width)
        self.out = nn.Linear(width, twist_dim)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def encode(self, features: torch.Tensor) -> torch.Tensor:
        """Per-step conditioning ``(B, H, W)``: computed once per chunk, reused by every denoising step."""
        return self.feature_proj(features) + self.position

    def forward(self, cond: torch.Tensor, x_in: torch.Tensor, c_noise: torch.Tensor) -> torch.Tensor:
        """``cond (B, H, W)`` from :meth:`encode`, standardized noisy chunk ``x_in (B, H, 6)``, ``c_noise (B,)``."""
        dtype = cond.dtype
        noise = self.noise_embed(self.noise_fourier(c_noise).to(dtype))
        tokens = cond + self.step_in(x_in.to(dtype)) + noise[:, None, :]
        return self.out(self.norm_out(self.mixer(tokens)))
