"""FB: forward-backward representations (Touati & Ollivier 2021; Touati et al. 2023).

FB is the plain member of the forward-backward family: the config (:class:`FBConfig`), the
inference model (:class:`FBModel`) and the whole update live in ``zsrl_bench.fb_agent`` so that
VCFB and MCFB reuse them; the loss math is in ``zsrl_bench.fb_losses``. FB adds no term to the
F/B loss (the base class's ``extra_fb_loss`` hook returns nothing).

One update: z sampling -> F/B step on L_FB + L_ortho [+ L_Q] -> actor step -> Polyak targets.
Formulas and deviations from the references: ``docs/methods/fb.md``.
"""

from __future__ import annotations

from zsrl_bench.fb_agent import FBAgentBase, FBConfig, FBModel
from zsrl_bench.registry import register

__all__ = ["FBAgent", "FBConfig", "FBModel"]


@register("fb", FBConfig, "Forward-backward representations (Touati & Ollivier 2021)")
class FBAgent(FBAgentBase):
    """FB training agent: :class:`~zsrl_bench.fb_agent.FBAgentBase` with no extra loss term."""
