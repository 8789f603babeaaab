"""Diagnostics for the .ankle language: GCC-style messages with the source line and a caret.

Every user mistake in a spec becomes a `Diagnostic`; the compiler collects them all
and raises one `SpecError` so the user sees every problem at once.
"""
from __future__ import annotations

import difflib
import os
from dataclasses import dataclass, field
from typing import Iterable, Literal

Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Diagnostic:
    severity: Severity
    message: str
    file: str = "<spec>"
    line: int = 0
    col: int = 0
    hint: str = ""

    @property
    def is_error(self) -> bool:
        return self.severity == "error"

    def render(self, source_lines: dict[str, list[str]] | None = None) -> str:
        """`FILE:LINE:COL: error: MESSAGE`, then the source line, a caret, and the hint."""
        where = f"{self.file}:{self.line}:{self.col}" if self.line else self.file
        out = [f"{where}: {self.severity}: {self.message}"]
        text = _source_line(self.file, self.line, source_lines)
        if text is not None:
            out.append(text.rstrip("\n"))
            caret_pad = "".join("\t" if ch == "\t" else " " for ch in text[: max(self.col - 1, 0)])
            out.append(caret_pad + "^")
        if self.hint:
            out.append(f"  hint: {self.hint}")
        return "\n".join(out)


def _source_line(file: str, line: int, cache: dict[str, list[str]] | None) -> str | None:
    if line <= 0:
        return None
    lines = cache.get(file) if cache else None
    if lines is None:
        if not os.path.isfile(file):
            return None
        try:
            with open(file, encoding="utf-8", errors="replace") as fh:
                lines = fh.read().splitlines()
        except OSError:
            return None
    return lines[line - 1] if line <= len(lines) else None


class SpecError(Exception):
    """One or more errors in a spec (warnings may ride along)."""

    def __init__(self, diagnostics: Iterable[Diagnostic], sources: dict[str, list[str]] | None = None):
        self.diagnostics: list[Diagnostic] = list(diagnostics)
        self.sources = sources or {}
        super().__init__(self.summary())

    @property
    def errors(self) -> list[Diagnostic]:
        return [d for d in self.diagnostics if d.is_error]

    def summary(self) -> str:
        errs = self.errors
        first = errs[0] if errs else (self.diagnostics[0] if self.diagnostics else None)
        if first is None:
            return "spec error"
        more = f" (and {len(errs) - 1} more)" if len(errs) > 1 else ""
        return f"{first.file}:{first.line}:{first.col}: {first.message}{more}"

    def render(self) -> str:
        body = "\n".join(d.render(self.sources) for d in self.diagnostics)
        n = len(self.errors)
        w = len(self.diagnostics) - n
        tail = f"{n} error{'s' if n != 1 else ''}" + (f", {w} warning{'s' if w != 1 else ''}" if w else "")
        return f"{body}\n{tail}"


def did_you_mean(name: str, candidates: Iterable[str]) -> str:
    """A `did you mean 'x'?` hint, or '' if nothing is close."""
    cands = sorted(set(candidates))
    close = difflib.get_close_matches(name, cands, n=1, cutoff=0.6)
    if close:
        return f"did you mean '{close[0]}'?"
    return ""


@dataclass
class DiagnosticSink:
    """Collects diagnostics while a stage runs."""

    items: list[Diagnostic] = field(default_factory=list)
    _seen: set = field(default_factory=set, repr=False)  # dedup in O(1): a spec may have thousands of errors

    def error(self, message: str, span=None, hint: str = "") -> None:
        self._add("error", message, span, hint)

    def warning(self, message: str, span=None, hint: str = "") -> None:
        self._add("warning", message, span, hint)

    def _add(self, severity: Severity, message: str, span, hint: str) -> None:
        file, line, col = (span.file, span.line, span.col) if span is not None else ("<spec>", 0, 0)
        d = Diagnostic(severity, message, file, line, col, hint)
        if d not in self._seen:
            self._seen.add(d)
            self.items.append(d)

    @property
    def has_errors(self) -> bool:
        return any(d.is_error for d in self.items)
