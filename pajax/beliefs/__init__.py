"""pajax.beliefs: GP (grid) and Gaussian (Kalman) beliefs."""

from pajax.beliefs import gaussian, gp

__all__ = ["gaussian", "gp"]
