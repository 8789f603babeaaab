"""The proof tier's set-up (tests/concealed_cases.py: STEP_DEG, CONTACT_RES) is fine enough for its truths.

The proof tests record each truth and diagnose it at STEP_DEG.  Where that step puts the truth on another
branch than finer steps do, the recordings (and the held-out confirmation with them) measure the
discretisation, not the effect: at 10 deg the talonavicular band's held-out DF20_EV20_ER30 sat on a knife edge
between three branches of calcaneus dy (the truth 1.10 RMS SDs from its recordings, the truth with 36 instead
of 40 N/mm per fiber 20.1), and test_concealed_talonavicular_band failed whatever was fitted.  Here the truth's
noiseless recordings at STEP_DEG must agree with those at half of it within the diagnosis's own search-step
tolerance (anklelang.diagnose.search_steps: max 1 and RMS 0.3 recording SDs).
"""
from __future__ import annotations

import numpy as np
import pytest

from concealed_cases import CASES, CHANNELS, CONTACT_RES, REFINED, STEP_DEG, _truth_model

# the two truths 10 deg steps put on another branch (session 15: held-out RMS 25.7 and 6.6 SDs from 1.25 deg)
KINDS = ("tn_band", "fibula_push")


def _noiseless(kind: str, step: float) -> np.ndarray:
    from anklelang.compiler import compile_text
    from anklelang.diagnose.synthetic import recordings_from_model

    rows = recordings_from_model(_truth_model(kind, compile_text), CASES, CHANNELS, step_deg=step,
                                 contact_resolution=CONTACT_RES, noise={"deg": 0.0, "mm": 0.0})
    return np.array([r["value"] / (0.5 if r["unit"] == "deg" else 0.2) for r in rows])  # in recording SDs


@pytest.mark.parametrize("kind", KINDS)
def test_the_proof_step_puts_the_truth_where_finer_steps_do(kind):
    import os

    from anklelang.diagnose.search_steps import AGREE_MAX, AGREE_RMS

    if not os.path.isfile(REFINED):
        pytest.skip("specs/refined.ankle missing")
    d = _noiseless(kind, STEP_DEG) - _noiseless(kind, STEP_DEG / 2)
    assert np.abs(d).max() <= AGREE_MAX and np.sqrt(np.mean(d ** 2)) <= AGREE_RMS, (kind, np.abs(d).max())
