"""Training: the offline trainer, batched zero-shot evaluation, M/Q diagnostics."""
