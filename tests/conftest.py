"""Shared test fixtures."""
from __future__ import annotations

import pytest

from anklelang.tiny_model import TINY_SPEC_TEMPLATE, tiny_spec_text, tiny_study_block, write_tiny_spec  # noqa: F401


@pytest.fixture(scope="session")
def tiny_spec_files():
    """`write_tiny_spec(directory, b_fibers=4, b_toe=0.5, extra="") -> Path` of the written spec."""
    return write_tiny_spec
