"""What the methods of marbaga/td_jepa_public share here: its launchers' per-domain values and
the small presets.

TD-JEPA, TD-JEPA (symmetric), RLDP, BYOL, BYOL-gamma and ICVF (``algorithms/``) take these; the
networks are ``zsrl_bench.nets.latent``.
"""

from __future__ import annotations

from typing import Any

#: every proprio launcher of td_jepa_public (``scripts/train/proprio/launch_*_dmc.py``) gives
#: its ``pointmass`` sweep discount 0.99 and lr_actor 1e-6; walker, cheetah and quadruped keep
#: the base config (0.98, 1e-4)
POINTMASS_LAUNCHER_VALUES: dict[str, Any] = {"gamma": 0.99, "lr_actor": 1e-6}


def launcher_values(domain: str) -> dict[str, Any]:
    """Per-domain values td_jepa_public's launchers pass: the point-mass maze's, else none."""
    return dict(POINTMASS_LAUNCHER_VALUES) if domain == "point_mass_maze" else {}


def latent_presets(**widths: str) -> dict[str, dict[str, Any]]:
    """``demo`` and ``tiny`` sizes: each keyword names a width field and whether it is a
    ``wide`` (1024 at the defaults) or ``narrow`` (256) one."""
    sizes = {"demo": {"wide": 256, "narrow": 128, "batch_size": 256},
             "tiny": {"wide": 32, "narrow": 16, "batch_size": 32, "z_dim": 8}}
    out: dict[str, dict[str, Any]] = {}
    for name, size in sizes.items():
        preset = {field: size[kind] for field, kind in widths.items()}
        preset["batch_size"] = size["batch_size"]
        if "z_dim" in size:
            preset["z_dim"] = size["z_dim"]
        out[name] = preset
    return out

