"""BREEZE's per-domain hyperparameters, as data: the paper's appendix tables.

``table:hyp_domain_full`` (full ExORL datasets and D4RL Kitchen) and ``table:hyp_domain_small``
(the 100k-transition subsamples). Each row gives, in the paper's column order,
(K_train, rho_a, K_eval, expectile tau, F-reg coef. omega_q, diffusion steps T, temperature alpha),
stored under the ``BreezeConfig`` field names of :data:`FIELDS`.

:func:`breeze_hparams` picks the row for a run from (domain, dataset, regime); BREEZE's
``BreezeConfig.for_run`` returns it so that the trainer applies it before presets and
``agent.<field>=`` overrides.
"""

from __future__ import annotations

from typing import Any

# BreezeConfig fields, in the tables' column order
FIELDS = ("k_train", "rho_a", "k_eval", "expectile", "omega_q", "diffusion_steps", "alpha")

# table:hyp_domain_full
FULL: dict[tuple[str, str], tuple[int, float, int, float, float, int, float]] = {
    ("walker", "rnd"): (9, 0.1, 64, 0.99, 0.001, 5, 0.05),
    ("walker", "aps"): (9, 0.1, 64, 0.99, 0.001, 5, 0.05),
    ("walker", "proto"): (9, 0.1, 64, 0.99, 0.001, 5, 0.05),
    ("walker", "diayn"): (9, 0.1, 64, 0.99, 0.001, 5, 0.05),
    ("jaco", "rnd"): (1, 0.0, 64, 0.99, 0.001, 10, 0.05),
    ("jaco", "aps"): (9, 0.1, 64, 0.99, 0.0001, 5, 0.05),
    ("jaco", "proto"): (1, 0.0, 64, 0.99, 0.001, 10, 0.05),
    ("jaco", "diayn"): (9, 0.1, 64, 0.99, 0.0001, 5, 0.05),
    ("quadruped", "rnd"): (1, 0.0, 64, 0.99, 0.001, 10, 0.05),
    ("quadruped", "aps"): (1, 0.0, 64, 0.99, 0.001, 10, 0.05),
    ("quadruped", "proto"): (1, 0.0, 64, 0.99, 0.001, 10, 0.05),
    ("quadruped", "diayn"): (1, 0.0, 64, 0.99, 0.001, 10, 0.05),
    ("kitchen", "mixed"): (1, 0.0, 16, 0.7, 0.001, 5, 0.1),
    ("kitchen", "partial"): (2, 0.2, 4, 0.7, 0.001, 5, 0.08),
}

# table:hyp_domain_small (100k transitions); no Kitchen rows in the paper
SMALL: dict[tuple[str, str], tuple[int, float, int, float, float, int, float]] = {
    ("walker", "rnd"): (2, 0.2, 32, 0.99, 0.0001, 10, 0.05),
    ("walker", "aps"): (2, 0.2, 32, 0.99, 0.0001, 10, 0.05),
    ("walker", "proto"): (2, 0.2, 32, 0.99, 0.001, 10, 0.05),
    ("walker", "diayn"): (8, 0.2, 32, 0.99, 0.001, 10, 0.05),
    ("jaco", "rnd"): (1, 0.0, 32, 0.99, 0.0001, 10, 0.05),
    ("jaco", "aps"): (1, 0.0, 32, 0.99, 0.0001, 10, 0.05),
    ("jaco", "proto"): (1, 0.0, 32, 0.99, 0.0001, 10, 0.05),
    ("jaco", "diayn"): (1, 0.0, 32, 0.99, 0.0001, 10, 0.05),
    ("quadruped", "rnd"): (2, 0.2, 32, 0.99, 0.001, 10, 0.05),
    ("quadruped", "aps"): (1, 0.0, 32, 0.99, 0.001, 10, 0.05),
    ("quadruped", "proto"): (2, 0.2, 32, 0.99, 0.001, 10, 0.05),
    ("quadruped", "diayn"): (2, 0.2, 32, 0.99, 0.0001, 10, 0.05),
}

# the row used for a dataset the tables do not list (e.g. ``random`` or a local collection):
# the domain's RND row, the paper's headline dataset (Kitchen: mixed)
FALLBACK_DATASET = {"walker": "rnd", "jaco": "rnd", "quadruped": "rnd", "kitchen": "mixed"}


def _dataset_key(domain: str, dataset: str) -> str:
    """Normalise a dataset name: lower case; Kitchen's ``kitchen-mixed-v0`` or
    ``D4RL/kitchen/mixed-v2`` spellings become ``mixed``."""
    name = dataset.lower()
    if domain == "kitchen":
        for known in ("mixed", "partial"):
            if known in name:
                return known
    return name


def breeze_hparams(domain: str, dataset: str, regime: str) -> dict[str, Any]:
    """BREEZE's per-domain settings for a run, as ``BreezeConfig`` overrides.

    ``regime`` is the trainer's: ``full``, or a subsample such as ``100k``. Any subsample uses the
    small-data table (the paper has one small regime, 100k), except for domains that table lacks
    (Kitchen), which use the full table. A dataset the tables do not list uses the domain's
    :data:`FALLBACK_DATASET` row; an unknown domain returns ``{}`` (the config defaults, which are
    the Walker-RND full row).
    """
    domain = domain.lower()
    if domain not in FALLBACK_DATASET:
        return {}
    key = _dataset_key(domain, dataset)
    table = FULL
    if regime != "full" and any(d == domain for d, _ in SMALL):
        table = SMALL
    row = table.get((domain, key)) or table[(domain, FALLBACK_DATASET[domain])]
    return dict(zip(FIELDS, row, strict=True))
