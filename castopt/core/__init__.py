"""Numba kernels on plain float arrays.

This package must import neither casadi nor h5py (enforced by ``tests/test_core_imports.py``):
it is what runs in the online loop.
"""

from castopt.core.jit import jit

__all__ = ["jit"]
