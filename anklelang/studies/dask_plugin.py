"""A Dask worker plugin that registers a study's evaluators in every worker process.

Workers started or restarted after registration get them too, so a task that lost its
worker is simply rerun elsewhere (scattered data would be lost with the worker).
"""
from __future__ import annotations

from distributed import WorkerPlugin

from anklelang.studies.evaluator import EvaluatorRef


class InstallEvaluators(WorkerPlugin):
    name = "anklelang-evaluators"

    def __init__(self, refs: dict[str, EvaluatorRef]):
        self.refs = refs

    def setup(self, worker) -> None:
        from anklelang.studies import execute

        execute._REFS.update(self.refs)
