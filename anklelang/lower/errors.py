"""Which exceptions from the geometry code mean "this input is degenerate" (a user's problem).

The lowering reports those at the spec object as "geometry failed"; any other exception is
a bug in anklec and propagates (the CLI prints it as an internal error, with the traceback
under --debug), so an internal TypeError can never pass as a user diagnostic.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import QhullError

# geometry functions reject degenerate input with ValueError; singular frames and flat hulls
# surface as LinAlgError and QhullError
GEOMETRY_ERRORS = (ValueError, np.linalg.LinAlgError, QhullError)
