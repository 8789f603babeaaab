"""Declaration values -> IR values: spans, vectors, matrices."""
from __future__ import annotations

import numpy as np

from anklelang import ast as A
from anklelang import model as M


def _span(sp: A.Span | None) -> M.Span | None:
    return None if sp is None else M.Span(file=sp.file, line=sp.line, col=sp.col)


def _v(x) -> tuple[float, float, float]:
    a = np.asarray(x, float).reshape(3)
    return (float(a[0]), float(a[1]), float(a[2]))


def _vecs(a) -> list[tuple[float, float, float]]:
    return [_v(r) for r in np.asarray(a, float).reshape(-1, 3)]


def _mat(R) -> tuple:
    return tuple(_v(r) for r in np.asarray(R, float))
