"""pajax.beliefs: GP (grid), Gaussian (Kalman) and weighted-particle beliefs."""

from pajax.beliefs import gaussian, gp, particles

__all__ = ["gaussian", "gp", "particles"]
