"""Foundation: user errors, atomic file writes, data/results roots, the config builder."""
