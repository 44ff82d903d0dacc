"""Plug-in algorithms: each module registers its method with ``zsrl_bench.agents.registry``.

``fb.py`` (FB, on which VCFB and MCFB build), ``vcfb.py``, ``mcfb.py``, ``sf_lap.py``,
``hilp.py``, ``breeze/``; the bases two methods share, ``conservative_fb.py`` and
``successor_features.py``, register nothing themselves.
"""
