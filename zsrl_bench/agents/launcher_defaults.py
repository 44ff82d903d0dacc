"""Per-domain values the reference launchers pass over their agents' configs.

zero-shot-rl's ``main_exorl.py`` (the FB, VCFB/MCFB and SF branches) and BREEZE's
``main_offline.py`` set ``discount = 0.99`` and ``z_dimension = 100`` whenever the domain is
``point_mass_maze``; every other domain keeps the argparse defaults (0.98, 50). Methods whose
runs came from those launchers return :func:`maze_launcher_defaults` from their ``for_run``.
The method pages (``docs/methods/*.md``, "The launcher's effective values") give file and line.
"""

from __future__ import annotations

from typing import Any

MAZE_DOMAIN = "point_mass_maze"

#: the maze branch's values, under this project's field names (``gamma``, ``z_dim``)
MAZE_LAUNCHER_VALUES: dict[str, Any] = {"gamma": 0.99, "z_dim": 100}


def maze_launcher_defaults(domain: str) -> dict[str, Any]:
    """``{"gamma": 0.99, "z_dim": 100}`` for the maze, ``{}`` for every other domain."""
    return dict(MAZE_LAUNCHER_VALUES) if domain.lower() == MAZE_DOMAIN else {}
