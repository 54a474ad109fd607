"""pajax: JAX-vectorized online POMDP planning with prioritized action branching."""

__version__ = "0.1.0"
