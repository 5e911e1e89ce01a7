"""Implicit reference solver: the verification oracle of the Warp engine (same model and mesh,
independent integrator and no shared kernels)."""
from .newmark import simulate_reference

__all__ = ["simulate_reference"]
