"""How a study names the function it samples, so any worker process can rebuild it.

Studies never hold a live simulator: they hold an `EvaluatorRef` — an importable
factory ``"module:function"`` plus JSON-able keyword arguments.  A worker calls the
factory once (the model is compiled/validated once per process, then cached) and
reuses the returned ``evaluate(params) -> {response: value}`` for every sample.
The same study therefore runs in-process, in a local process pool or on a Dask
cluster, and tests can swap in a synthetic function.
"""
from __future__ import annotations

import hashlib
import importlib
import json
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Callable

Evaluate = Callable[[dict[str, float]], dict[str, float]]

_CACHE: dict[str, Evaluate] = {}


@dataclass(frozen=True)
class EvaluatorRef:
    target: str  # "package.module:factory"
    kwargs: dict[str, Any] = field(default_factory=dict)

    @cached_property
    def key(self) -> str:
        """Identity of the evaluator (part of a study's hash and the per-process cache key)."""
        text = json.dumps({"target": self.target, "kwargs": self.kwargs}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def resolve(self) -> Evaluate:
        """The evaluate function, built once per process."""
        key = self.key
        fn = _CACHE.get(key)
        if fn is None:
            fn = load_factory(self.target)(**self.kwargs)
            _CACHE[key] = fn
        return fn


def load_factory(target: str) -> Callable[..., Evaluate]:
    """Import ``module:function``; a clear ValueError if it is not there."""
    module_name, sep, attr = target.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"evaluator {target!r} must look like 'package.module:function'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"evaluator {target!r}: cannot import {module_name!r} ({exc})") from None
    try:
        return getattr(module, attr)
    except AttributeError:
        raise ValueError(f"evaluator {target!r}: module {module_name!r} has no {attr!r}") from None
