"""The force model and its compiled kernels.

Importing the package first gives numba scipy's BLAS table alone (`numba_blas`): numba's CPU
target, set up at the first kernel call, would otherwise import all of scipy.linalg for it.
"""
from anklelang.physics.numba_blas import preload_cython_blas

preload_cython_blas()
