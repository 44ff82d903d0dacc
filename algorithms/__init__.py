"""Plug-in algorithms: each module registers one method with ``zsrl_bench.registry.register``."""
