"""A durable, append-only store of finished samples (one JSON line each, fsync'ed).

A study of 1000 simulations must survive a killed process or machine: each sample
is written and flushed to disk the moment it finishes, so at most the samples in
flight are lost.  The first line identifies the study (a hash of its definition,
seed and sample count); ``--resume`` refuses a store written for anything else.
A line cut short by a kill is detected and dropped when the store is reopened.

Failed samples are records too (status "failed" with the reason), so a resumed
run neither repeats them nor silently forgets them.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class StoreMismatch(Exception):
    """The output directory holds results of a different study (or no --resume)."""


@dataclass
class SampleRecord:
    index: int
    status: str  # "ok" | "failed"
    params: dict[str, float]
    responses: dict[str, float] = field(default_factory=dict)
    reason: str = ""
    seconds: float = 0.0
    driver: dict = field(default_factory=dict)  # which driver's answer is stored and why (model_eval)
    cpu: dict = field(default_factory=dict)  # CPU seconds of the worker: "total" and its parts (model_eval)

    def to_json(self) -> str:
        d = {"kind": "sample", "index": self.index, "status": self.status, "params": self.params,
             "responses": self.responses, "reason": self.reason, "seconds": round(self.seconds, 6)}
        if self.driver:
            d["driver"] = self.driver
        if self.cpu:
            d["cpu_s"] = {k: round(v, 4) for k, v in self.cpu.items()}
        return json.dumps(d, sort_keys=True, allow_nan=True)

    @classmethod
    def from_dict(cls, d: dict) -> "SampleRecord":
        return cls(int(d["index"]), str(d["status"]), dict(d["params"]), dict(d.get("responses", {})),
                   str(d.get("reason", "")), float(d.get("seconds", 0.0)), dict(d.get("driver", {})),
                   {k: float(v) for k, v in d.get("cpu_s", {}).items()})


def definition_hash(definition: Any) -> str:
    """sha256 of a JSON-able description of the study (definition + seed + N + model)."""
    text = json.dumps(definition, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


class ResultStore:
    """``DIR/samples.jsonl``: a header line, then one line per finished sample."""

    FILE = "samples.jsonl"

    def __init__(self, directory: Path, study_hash: str, header: dict | None = None, *,
                 resume: bool = False, read_only: bool = False):
        """`read_only` reads what is there (e.g. while another process still runs the study)."""
        self.directory = Path(directory)
        self.read_only = read_only
        self.path = self.directory / self.FILE
        self.study_hash = study_hash
        self.records: dict[int, SampleRecord] = {}
        if read_only:
            if not self.path.exists():
                raise StoreMismatch(f"{self.path}: no study results to report")
            self._load()
            self._fh = None
            return
        self.directory.mkdir(parents=True, exist_ok=True)
        if self.path.exists() and _has_samples(self.path):
            if not resume:
                raise StoreMismatch(f"{self.path} already holds study results; pass --resume to "
                                    "continue them or choose another output directory")
            self._load()
        else:  # new, or only the header of a run that finished no sample: start afresh
            self.path.unlink(missing_ok=True)
            self._write_line(json.dumps({"kind": "header", "study_hash": study_hash,
                                         **(header or {})}, sort_keys=True))
        self._fh = open(self.path, "a", encoding="utf-8")

    # -- reading -------------------------------------------------------------------------
    def _load(self) -> None:
        with open(self.path, "rb") as fh:
            data = fh.read()
        good_end = data.rfind(b"\n") + 1
        if good_end < len(data) and not self.read_only:  # a line cut short by a kill: drop it
            with open(self.path, "r+b") as fh:
                fh.truncate(good_end)
                os.fsync(fh.fileno())
            data = data[:good_end]
        lines = data.decode("utf-8").splitlines()
        try:
            header = json.loads(lines[0])
        except (IndexError, json.JSONDecodeError):
            raise StoreMismatch(f"{self.path}:1: not a study store (unreadable header)") from None
        if header.get("study_hash") != self.study_hash:
            raise StoreMismatch(
                f"{self.path} was written for a different study definition, seed or sample count "
                f"(hash {str(header.get('study_hash'))[:12]} vs {self.study_hash[:12]}); "
                "resume with the same settings or use another output directory")
        for lineno, line in enumerate(lines[1:], start=2):
            try:
                d = json.loads(line)
            except json.JSONDecodeError:
                raise StoreMismatch(f"{self.path}:{lineno}: corrupt record") from None
            if d.get("kind") == "sample" and int(d["index"]) not in self.records:
                self.records[int(d["index"])] = SampleRecord.from_dict(d)

    # -- writing -------------------------------------------------------------------------
    def _write_line(self, line: str) -> None:
        with open(self.path, "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def add(self, record: SampleRecord) -> None:
        """Append and fsync one finished sample (a duplicate index is ignored)."""
        if record.index in self.records:
            return
        if self._fh is None:
            raise RuntimeError("this result store was opened read-only")
        self._fh.write(record.to_json() + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.records[record.index] = record

    def close(self) -> None:
        if self._fh is not None and not self._fh.closed:
            self._fh.close()

    def __enter__(self) -> "ResultStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- queries -------------------------------------------------------------------------
    def done(self) -> set[int]:
        return set(self.records)

    def sorted_records(self) -> list[SampleRecord]:
        return [self.records[i] for i in sorted(self.records)]


def _has_samples(path: Path) -> bool:
    with open(path, "rb") as fh:
        fh.readline()
        return bool(fh.readline().strip())


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write JSON via a temporary file + fsync + rename, so readers never see half a file."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, sort_keys=True, indent=1)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class EvaluationCache:
    """``DIR/evaluations.jsonl``: evaluations keyed by a hash of (evaluator, parameters).

    The optimizers are deterministic for a given seed, so a resumed optimization asks
    for the same parameter sets again: every one already on disk is answered from here
    and only the rest is simulated.  Written and fsync'ed one line per evaluation.
    """

    FILE = "evaluations.jsonl"

    def __init__(self, directory: Path, study_hash: str, *, resume: bool = False):
        self.path = Path(directory) / self.FILE
        Path(directory).mkdir(parents=True, exist_ok=True)
        self.entries: dict[str, dict] = {}
        self.hits = 0
        if self.path.exists() and self.path.stat().st_size > 0:
            if not resume:
                raise StoreMismatch(f"{self.path} already holds evaluations; pass --resume to reuse them "
                                    "or choose another output directory")
            with open(self.path, "rb") as fh:
                data = fh.read()
            end = data.rfind(b"\n") + 1
            if end < len(data):
                with open(self.path, "r+b") as fh:
                    fh.truncate(end)
                    os.fsync(fh.fileno())
            lines = data[:end].decode("utf-8").splitlines()
            header = json.loads(lines[0]) if lines else {}
            if header.get("study_hash") != study_hash:
                raise StoreMismatch(f"{self.path} was written for a different optimization (definition, "
                                    "data or seed); use another output directory")
            for line in lines[1:]:
                d = json.loads(line)
                self.entries.setdefault(d["key"], d)
        else:
            with open(self.path, "w", encoding="utf-8") as fh:
                fh.write(json.dumps({"kind": "header", "study_hash": study_hash}) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
        self._fh = open(self.path, "a", encoding="utf-8")

    @staticmethod
    def key(evaluator_key: str, params: dict[str, float]) -> str:
        text = json.dumps({"e": evaluator_key, "p": {k: repr(float(v)) for k, v in sorted(params.items())}})
        return hashlib.sha256(text.encode()).hexdigest()

    def get(self, key: str) -> dict | None:
        d = self.entries.get(key)
        if d is not None:
            self.hits += 1
        return d

    def put(self, key: str, status: str, responses: dict[str, float], reason: str = "",
            params: dict[str, float] | None = None) -> None:
        """Append one evaluation; `params` (the parameter set) is kept for reading the path back."""
        if key in self.entries:
            return
        d = {"key": key, "status": status, "responses": responses, "reason": reason}
        if params is not None:
            d["params"] = {k: float(v) for k, v in params.items()}
        self._fh.write(json.dumps(d, sort_keys=True) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.entries[key] = d

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.close()
