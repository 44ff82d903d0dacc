"""BREEZE's attention-based forward and backward representations (paper §4.3, App. C).

- :class:`AttentionForwardNet` F(s, a, z): the embeddings phi(s, z) and phi(s, a) form a length-2
  token sequence, refined by self-attention blocks, flattened and read out by two heads.
- :class:`TransformerBackwardNet` B(s): one state token through a post-norm encoder-decoder
  transformer (``nn.Transformer``'s layout) with one learned decoder query.

With a single source token and a single query, every attention softmax is over one key and equals
1, so attention reduces to its value and output projections: out = W_o (W_v x + b_v) + b_o. The
backward net computes exactly that (the query and key projections cannot change the output, so
they are not stored), and attention-probability dropout, which on a 1 x 1 softmax zeroes a head's
whole output, becomes a per-head dropout mask on the values. In eval mode it equals
``nn.Transformer`` with the same weights (checked in the tests).

Shape letters: N = batch (B is the backward map), o = obs dim, a = action dim, d = z dim,
e = token width.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional

from zsrl_bench.nets.layers import EnsembleMLP, mlp, orthogonal_init_, sqrt_d_normalize


class RMSNorm(nn.Module):
    """x -> sqrt(e) * x / ||x|| * g with a learned gain g (init 1): [..., e] -> [..., e]."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.scale = math.sqrt(dim)
        self.gain = nn.Parameter(torch.ones(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return functional.normalize(x, dim=-1) * (self.scale * self.gain)


class TokenMixingBlock(nn.Module):
    """One F block on a short token sequence: x [N, L, e] -> [N, L, e].

    a = SelfAttention(x) (single head, softmax(q k^T / sqrt(e)) v, no output projection);
    r = a + FF(LayerNorm(a)) with FF = RMSNorm-Linear(e, ff)-GELU-Dropout-Linear(ff, e)-Dropout;
    out = LayerNorm(Dropout(r)). The attention has no residual; the FF has one (official code,
    ``agents/breeze/utils/base.py`` AttentionForwardRepresentation: norm_i before feedforward_i).
    q, k, v come from one fused Linear(e, 3e) whose three blocks are initialised separately.
    """

    def __init__(self, dim: int, ff_dim: int, dropout: float) -> None:
        super().__init__()
        self.qkv = nn.Linear(dim, 3 * dim)
        self.ff_norm = nn.LayerNorm(dim)
        self.ff = nn.Sequential(RMSNorm(dim), nn.Linear(dim, ff_dim), nn.GELU(),
                                nn.Dropout(dropout), nn.Linear(ff_dim, dim), nn.Dropout(dropout))
        self.dropout = nn.Dropout(dropout)
        self.norm = nn.LayerNorm(dim)

    def reset_qkv_orthogonal_(self) -> None:
        """Orthogonal init of each q, k, v block and zero bias (three separate Linears' init)."""
        with torch.no_grad():
            for block in self.qkv.weight.chunk(3, dim=0):
                nn.init.orthogonal_(block)
            self.qkv.bias.zero_()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        q, k, v = self.qkv(x).chunk(3, dim=-1)  # N x L x e each
        attended = functional.scaled_dot_product_attention(q, k, v)  # scale 1/sqrt(e)
        return self.norm(self.dropout(attended + self.ff(self.ff_norm(attended))))


class AttentionForwardNet(nn.Module):
    """F(s, a, z) with ``n_heads`` heads: the same call as FB's
    :class:`zsrl_bench.nets.forward_backward.ForwardNet`.

    phi(s, z), phi(s, a): MLPs (``preprocessor_dims``, ReLU, ReLU at the end); tokens
    [phi(s, z), phi(s, a)] -> ``blocks`` x :class:`TokenMixingBlock` -> flatten (2e) -> heads
    Linear(2e, head_hidden)-Linear(head_hidden, d) (no activation between, as the official code),
    evaluated as one :class:`EnsembleMLP`. Orthogonal init, zero biases.
    forward: obs [N, o], action [N, a], z [N, d] -> [n_heads, N, d].
    """

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int,
                 preprocessor_dims: Sequence[int] = (1024, 1024, 512), blocks: int = 2,
                 ff_dim: int = 2048, head_hidden_dim: int = 256, n_heads: int = 2,
                 dropout: float = 0.1) -> None:
        super().__init__()
        *pre_hidden, embed_dim = preprocessor_dims
        self.obs_action_embed = mlp(obs_dim + action_dim, pre_hidden, embed_dim,
                                    out_activation=True)
        self.obs_z_embed = mlp(obs_dim + z_dim, pre_hidden, embed_dim, out_activation=True)
        self.blocks = nn.Sequential(*(TokenMixingBlock(embed_dim, ff_dim, dropout)
                                      for _ in range(blocks)))
        self.heads = EnsembleMLP(2 * embed_dim, [head_hidden_dim], z_dim, n_heads,
                                 activation=nn.Identity)
        self.n_heads = n_heads
        orthogonal_init_(self)
        for block in self.blocks:
            block.reset_qkv_orthogonal_()

    def forward(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        h_sz = self.obs_z_embed(torch.cat([obs, z], dim=-1))  # N x e
        h_sa = self.obs_action_embed(torch.cat([obs, action], dim=-1))  # N x e
        tokens = self.blocks(torch.stack([h_sz, h_sa], dim=1))  # N x 2 x e
        return self.heads(tokens.flatten(1))  # n_heads x N x d


class SingleTokenAttention(nn.Module):
    """Multi-head attention whose keys are a single token: x [B or 1, e] -> [B or 1, e].

    softmax over one key is 1, so the output is W_o (W_v x_kv + b_v) + b_o for every head and
    query. In training mode each head's value is dropped with probability ``dropout`` (rescaled by
    1/(1-p)): nn.MultiheadAttention's dropout on its 1 x 1 attention probabilities.
    """

    def __init__(self, dim: int, heads: int, dropout: float) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"d_model {dim} is not divisible by {heads} heads")
        self.heads, self.p = heads, dropout
        self.value = nn.Linear(dim, dim)
        self.out = nn.Linear(dim, dim)
        self.reset_value_()

    def reset_value_(self) -> None:
        """nn.MultiheadAttention's in-projection init: xavier-uniform on the stacked [3e, e]
        matrix (of which this is the value block), zero bias."""
        dim = self.value.in_features
        bound = math.sqrt(6.0 / (dim + 3 * dim))
        with torch.no_grad():
            self.value.weight.uniform_(-bound, bound)
            self.value.bias.zero_()

    def forward(self, kv: torch.Tensor, batch: int | None = None) -> torch.Tensor:
        """``kv`` [N, e] -> [N, e]; ``batch``: expand a [1, e] input to N rows before dropout."""
        v = self.value(kv)
        if batch is not None:
            v = v.expand(batch, -1)
        if self.training and self.p > 0:
            n = v.shape[0]
            keep = functional.dropout(v.new_ones(n, self.heads, 1), self.p, training=True)
            v = (v.view(n, self.heads, -1) * keep).view(n, -1)
        return self.out(v)


def _feed_forward(dim: int, ff_dim: int, dropout: float) -> nn.Sequential:
    """nn.TransformerEncoderLayer's FF: Linear(e, ff)-ReLU-Dropout-Linear(ff, e)."""
    return nn.Sequential(nn.Linear(dim, ff_dim), nn.ReLU(), nn.Dropout(dropout),
                         nn.Linear(ff_dim, dim))


class EncoderLayer(nn.Module):
    """Post-norm encoder layer on one token: x = LN(x + Drop(SA(x))); x = LN(x + Drop(FF(x)))."""

    def __init__(self, dim: int, heads: int, ff_dim: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = SingleTokenAttention(dim, heads, dropout)
        self.ff = _feed_forward(dim, ff_dim, dropout)
        self.norm1, self.norm2 = nn.LayerNorm(dim), nn.LayerNorm(dim)
        self.drop1, self.drop2 = nn.Dropout(dropout), nn.Dropout(dropout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.norm1(x + self.drop1(self.self_attn(x)))
        return self.norm2(x + self.drop2(self.ff(x)))


class DecoderLayer(nn.Module):
    """Post-norm decoder layer on one query token t with a one-token memory m.

    t = LN(t + Drop(SA(t))); t = LN(t + Drop(CA(m))); t = LN(t + Drop(FF(t))). ``t`` may be the
    [1, e] learned query (first layer): it is broadcast to the batch before the first dropout.
    """

    def __init__(self, dim: int, heads: int, ff_dim: int, dropout: float) -> None:
        super().__init__()
        self.self_attn = SingleTokenAttention(dim, heads, dropout)
        self.cross_attn = SingleTokenAttention(dim, heads, dropout)
        self.ff = _feed_forward(dim, ff_dim, dropout)
        self.norm1, self.norm2, self.norm3 = (nn.LayerNorm(dim) for _ in range(3))
        self.drop1, self.drop2, self.drop3 = (nn.Dropout(dropout) for _ in range(3))

    def forward(self, t: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        n = memory.shape[0]
        batch = n if t.shape[0] != n else None
        sa = self.self_attn(t, batch)  # N x e
        t = self.norm1(t + self.drop1(sa))  # broadcasts a [1, e] query
        t = self.norm2(t + self.drop2(self.cross_attn(memory)))
        return self.norm3(t + self.drop3(self.ff(t)))


class TransformerBackwardNet(nn.Module):
    """B(s): Linear(o, e) state token -> encoder-decoder transformer -> Linear(e, d), sqrt(d)-norm.

    ``nn.Transformer(d_model=e, nhead=heads, num_encoder_layers, num_decoder_layers,
    dim_feedforward=ff_dim, dropout)`` semantics (post-norm layers, ReLU FF, a final LayerNorm
    after the encoder and after the decoder), source = the state token, target = one learned
    query (init N(0, 1)) plus the official code's decoder "position encoding"
    GELU(Linear(1, e)(0)) = GELU(b) of a learned bias b (init 0; its weight multiplies 0 and is
    not stored). Linear layers (attention output projections included): orthogonal,
    zero bias, as the official code's weight init; the value projections keep
    nn.MultiheadAttention's xavier init (a Parameter there, which that weight init skips).
    forward: obs [N, o] -> [N, d].
    """

    def __init__(self, obs_dim: int, z_dim: int, d_model: int = 256, heads: int = 8,
                 encoder_layers: int = 2, decoder_layers: int = 2, ff_dim: int = 2048,
                 dropout: float = 0.1, normalize: bool = True) -> None:
        super().__init__()
        self.input_proj = nn.Linear(obs_dim, d_model)
        self.encoder = nn.ModuleList(EncoderLayer(d_model, heads, ff_dim, dropout)
                                     for _ in range(encoder_layers))
        self.encoder_norm = nn.LayerNorm(d_model)
        self.decoder = nn.ModuleList(DecoderLayer(d_model, heads, ff_dim, dropout)
                                     for _ in range(decoder_layers))
        self.decoder_norm = nn.LayerNorm(d_model)
        self.output_proj = nn.Linear(d_model, z_dim)
        self.query = nn.Parameter(torch.randn(1, d_model))
        self.query_position_bias = nn.Parameter(torch.zeros(d_model))
        self.normalize = normalize
        orthogonal_init_(self)
        for m in self.modules():
            if isinstance(m, SingleTokenAttention):
                m.reset_value_()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        memory = self.input_proj(obs)  # N x e
        for layer in self.encoder:
            memory = layer(memory)
        memory = self.encoder_norm(memory)
        t = self.query + functional.gelu(self.query_position_bias)  # 1 x e
        for layer in self.decoder:
            t = layer(t, memory)
        out = self.output_proj(self.decoder_norm(t))  # N x d
        return sqrt_d_normalize(out) if self.normalize else out
