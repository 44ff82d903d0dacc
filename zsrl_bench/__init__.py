"""zsrl-bench: a benchmarking harness for offline zero-shot reinforcement learning."""

__version__ = "0.1.0"

import warnings

# dm_control probes GLFW at import; without a display that only warns. Physics needs no GL.
warnings.filterwarnings("ignore", message=".*DISPLAY environment variable is missing.*")
# dm-control 1.0.34's quadruped calls np.in1d (deprecated in NumPy 2); harmless at our pin.
warnings.filterwarnings("ignore", message=".*`in1d` is deprecated.*", category=DeprecationWarning)
