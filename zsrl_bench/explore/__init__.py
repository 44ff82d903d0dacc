"""Online exploration collectors that write ExORL-format datasets: rnd, aps, proto, diayn.

Each is URLB's agent on one shared DDPG backbone (:mod:`zsrl_bench.explore.backbone`) and
registers itself into ``zsrl_bench.data.policies.POLICIES`` on import, so
``zsrl collect policy=rnd`` finds it. Hyperparameters, sources and deviations:
``docs/collectors.md``.
"""

from zsrl_bench.explore import aps, diayn, proto, rnd  # noqa: F401  (registration)
from zsrl_bench.explore.backbone import DDPGConfig, ExplorationAgent

__all__ = ["DDPGConfig", "ExplorationAgent"]
