"""Perceiver IO blocks as in PerAct/GNFactor, attention through fused scaled-dot-product kernels."""

from __future__ import annotations

from typing import Optional

import torch
import torch.nn.functional as F
from torch import nn


class GEGLUFeedForward(nn.Module):
    """Linear(d, 2*mult*d) -> a * gelu(gate) -> Linear(mult*d, d)."""

    def __init__(self, dim: int, mult: int = 4):
        super().__init__()
        self.proj_in = nn.Linear(dim, dim * mult * 2)
        self.proj_out = nn.Linear(dim * mult, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, gate = self.proj_in(x).chunk(2, dim=-1)
        return self.proj_out(a * F.gelu(gate))


class Attention(nn.Module):
    """Multi-head attention of queries [B, N, dq] over context [B, M, dc] (pre-normed outside)."""

    def __init__(
        self,
        query_dim: int,
        context_dim: Optional[int] = None,
        heads: int = 8,
        dim_head: int = 64,
        dropout: float = 0.0,
    ):
        super().__init__()
        inner = heads * dim_head
        context_dim = context_dim or query_dim
        self.heads = heads
        self.dropout = dropout
        self.to_q = nn.Linear(query_dim, inner, bias=False)
        self.to_kv = nn.Linear(context_dim, inner * 2, bias=False)
        self.to_out = nn.Linear(inner, query_dim)

    def forward(self, x: torch.Tensor, context: Optional[torch.Tensor] = None) -> torch.Tensor:
        context = x if context is None else context
        b, n, _ = x.shape
        q = self.to_q(x).view(b, n, self.heads, -1).transpose(1, 2)
        k, v = (
            self.to_kv(context).view(b, context.shape[1], 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        )
        # Fused SDPA: never materialises the [N, M] attention matrix on kernels that support it.
        out = F.scaled_dot_product_attention(
            q, k, v, dropout_p=self.dropout if self.training else 0.0
        )
        return self.to_out(out.transpose(1, 2).reshape(b, n, -1))


class PreNormAttention(nn.Module):
    """LayerNorm on queries (and context) then attention."""

    def __init__(
        self, query_dim: int, context_dim: Optional[int], heads: int, dim_head: int, dropout: float
    ):
        super().__init__()
        self.norm = nn.LayerNorm(query_dim)
        self.norm_context = nn.LayerNorm(context_dim) if context_dim is not None else None
        self.attn = Attention(query_dim, context_dim, heads, dim_head, dropout)

    def forward(self, x: torch.Tensor, context: Optional[torch.Tensor] = None) -> torch.Tensor:
        if self.norm_context is not None:
            context = self.norm_context(context)
        return self.attn(self.norm(x), context)


class PreNormFF(nn.Module):
    """LayerNorm then GEGLU feed-forward."""

    def __init__(self, dim: int, mult: int):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.ff = GEGLUFeedForward(dim, mult)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.ff(self.norm(x))


class PerceiverIO(nn.Module):
    """Latents cross-attend the tokens, self-attend L times, tokens cross-attend the latents back.

        forward(tokens [B, N, token_dim]) -> [B, N, token_dim] (the decoder has no residual, as in
    PerAct).
    """

    def __init__(
        self,
        token_dim: int,
        num_latents: int,
        latent_dim: int,
        cross_heads: int,
        cross_dim_head: int,
        self_layers: int,
        self_heads: int,
        self_dim_head: int,
        decoder_heads: int,
        decoder_dim_head: int,
        ff_mult: int = 4,
        dropout: float = 0.1,
    ):
        super().__init__()
        self.latents = nn.Parameter(torch.randn(num_latents, latent_dim) * 0.02)
        self.cross_attn = PreNormAttention(
            latent_dim, token_dim, cross_heads, cross_dim_head, dropout
        )
        self.cross_ff = PreNormFF(latent_dim, ff_mult)
        self.layers = nn.ModuleList()
        for _ in range(self_layers):
            self.layers.append(
                nn.ModuleList(
                    [
                        # Dropout in the self-attention too, as the official code (attn_dropout).
                        PreNormAttention(latent_dim, None, self_heads, self_dim_head, dropout),
                        PreNormFF(latent_dim, ff_mult),
                    ]
                )
            )
        self.decoder_attn = PreNormAttention(
            token_dim, latent_dim, decoder_heads, decoder_dim_head, 0.0
        )

    def forward(
        self, tokens: torch.Tensor, latent_offset: Optional[torch.Tensor] = None
    ) -> torch.Tensor:
        """[B, N, token_dim] -> [B, N, token_dim].

        ``latent_offset`` [B, latent_dim], if given, is added to every latent before the
        cross-attention (a per-sample conditioning of the queries, e.g. the instruction).
        """
        x = self.latents.unsqueeze(0).expand(tokens.shape[0], -1, -1)
        if latent_offset is not None:
            x = x + latent_offset[:, None, :]
        x = self.cross_attn(x, tokens) + x
        x = self.cross_ff(x) + x
        for attn, ff in self.layers:
            x = attn(x) + x
            x = ff(x) + x
        return self.decoder_attn(tokens, x)
