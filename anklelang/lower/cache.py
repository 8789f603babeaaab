"""A process-wide, content-keyed memo of pure geometry results (a re-lowered variant reuses them)."""
from __future__ import annotations

from collections import OrderedDict

import numpy as np


_MEMO: "OrderedDict[tuple, object]" = OrderedDict()
# entries kept: a sensitivity study's variants respread every ligament whose fiber count they set
# (refined's `sensitivity`: ~800 (site, count) pairs over its nine ligaments, each entry a few kB of
# end points) and place a new IOM for every skewness; 512 evicted most of them before their reuse
_MEMO_MAX = 4096


def _memo(key: tuple, compute):
    """Process-wide memo of pure geometry results (recompiling a spec variant reuses them)."""
    hit = _MEMO.get(key)
    if hit is not None:
        _MEMO.move_to_end(key)
        return hit
    value = compute()
    _MEMO[key] = value
    if len(_MEMO) > _MEMO_MAX:
        _MEMO.popitem(last=False)
    return value


def _key(*parts) -> tuple:
    from anklelang.geometry.meshes import geometry_key

    out = []
    for p in parts:
        if hasattr(p, "vertices") and hasattr(p, "faces"):
            out.append(geometry_key(p))
        elif isinstance(p, np.ndarray):
            out.append(np.round(p.astype(float), 12).tobytes())
        else:
            out.append(p)
    return tuple(out)
