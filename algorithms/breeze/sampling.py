"""Acting by rejection sampling: the best of K policy samples per state by Q, in one batched
call, and its compiled form (``compile_act``) with the padding that keeps an evaluation to a few
graphs.

Shape letters: N = states, K = candidates per state, o = obs dim, a = action dim, d = z dim.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

MIN_PADDED_STATES = 16  # compile_act's smallest bucket of states per call


def rejection_sample(sample: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                     q_value: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor],
                     obs: torch.Tensor, z: torch.Tensor, k: int) -> torch.Tensor:
    """The best of k policy samples per state by Q, as one batched call of N*k rows.

    sample(obs [M, o], z [M, d]) -> actions [M, a]; q_value(obs, action, z) -> [M].
    obs [N, o], z [N, d] -> [N, a]: argmax_j q(s, a_j, z) over a_1..a_k ~ pi(s, z). k = 1 returns
    the single sample without scoring it.
    """
    n = obs.shape[0]
    rep_obs = obs.repeat_interleave(k, dim=0)  # N*K x o, the K copies of a state adjacent
    rep_z = z.repeat_interleave(k, dim=0)  # N*K x d
    candidates = sample(rep_obs, rep_z)  # N*K x a
    if k == 1:
        return candidates
    q = q_value(rep_obs, candidates, rep_z).view(n, k)  # N x K
    best = q.argmax(dim=1)  # N
    return candidates.view(n, k, -1)[torch.arange(n, device=obs.device), best]


def compiled_select(select_from_noise: Callable[..., torch.Tensor], device: torch.device
                    ) -> Callable[..., torch.Tensor]:
    """``select_from_noise(obs, z, noise, k)`` as one compiled graph for ``device``'s type
    (``compile_act``).

    Shapes are static: a call of N states is padded with zero rows (sliced off again) to a
    bucket that depends on the call alone, min(max(16, next power of two >= N), chunk), so
    the shrinking batches of an evaluation whose episodes end at different steps share a
    few graphs instead of recompiling per size (dynamo's limit is 8 per function), padding
    never passes ``max_sample_rows``, and a resumed run pads as an uninterrupted one.
    CUDA: ``mode="reduce-overhead"`` records the K x T denoising passes and the scoring as a
    CUDA graph, one launch per call; its outputs live in the graph's memory until the next
    call, so they are cloned. CPU: inductor's fused kernels.
    """
    cuda = device.type == "cuda"
    graph = torch.compile(select_from_noise, fullgraph=True, dynamic=False,
                          mode="reduce-overhead" if cuda else None)

    def compiled(obs: torch.Tensor, z: torch.Tensor, noise: torch.Tensor, k: int,
                 chunk: int) -> torch.Tensor:
        n = obs.shape[0]
        rows = min(max(MIN_PADDED_STATES, 1 << (n - 1).bit_length()), chunk)  # >= n
        if rows > n:  # zero states, z's and draws; their actions are discarded
            obs = torch.cat([obs, obs.new_zeros(rows - n, obs.shape[1])])
            z = torch.cat([z, z.new_zeros(rows - n, z.shape[1])])
            noise = torch.cat([noise, noise.new_zeros(
                noise.shape[0], (rows - n) * k, noise.shape[2])], dim=1)
        if not cuda:
            return graph(obs, z, noise, k)[:n]
        torch.compiler.cudagraph_mark_step_begin()
        return graph(obs, z, noise, k)[:n].clone()

    return compiled
