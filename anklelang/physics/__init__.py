"""The force model and its compiled kernels.

Importing the package first gives numba scipy's BLAS table alone (`numba_blas`): numba's CPU
target, set up at the first kernel call, would otherwise import all of scipy.linalg for it; and
it makes numba read the cached kernels without loading its compiler's registries first
(`numba_load`), which only compiling needs.
"""
from anklelang.physics.numba_blas import preload_cython_blas
from anklelang.physics.numba_load import install as _read_cache_without_registries

preload_cython_blas()
_read_cache_without_registries()
