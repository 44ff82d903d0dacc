"""Method-neutral network blocks: MLPs, ensembles, normalisation, the FB-family nets."""
