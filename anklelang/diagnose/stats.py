"""Information criteria and the evidence rule that keeps the diagnosis honest.

Residuals are normalised by the recording uncertainty, so the Gaussian
log-likelihood with known variance is -chi2/2 + const.  A mechanism with k
extra parameters is evidence of missing physics only when it beats the
recalibrated model by more than noise would (likelihood-ratio test), by a
decisive BIC margin, and on cases it was not fitted to.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats as sps

#: Decision thresholds (documented in docs/diagnosis.md).
LR_ALPHA = 1e-3  # likelihood-ratio test level
DELTA_BIC_MIN = 10.0  # "very strong" on the Kass & Raftery scale
HELDOUT_GAIN_MIN = 0.25  # held-out RMS must fall by at least this fraction...
HELDOUT_NOISE_RMS = 1.5  # ...unless the held-out cases already fit within noise: then it must not worsen
HELDOUT_WORSEN_MAX = 0.10


def chi2(z: np.ndarray) -> float:
    z = np.asarray(z, float)
    return float(np.sum(z * z))


def bic(chi2_value: float, k: int, n: int) -> float:
    return chi2_value + k * np.log(max(n, 1))


def aicc(chi2_value: float, k: int, n: int) -> float:
    corr = 2.0 * k * (k + 1) / (n - k - 1) if n - k - 1 > 0 else np.inf
    return chi2_value + 2.0 * k + corr


def lr_threshold(k: int, alpha: float = LR_ALPHA) -> float:
    """Chi-square drop that k extra parameters fitted to pure noise exceed with probability alpha."""
    return float(sps.chi2.ppf(1.0 - alpha, max(k, 1)))


@dataclass
class Evidence:
    """How one mechanism compares with recalibration alone."""

    n: int  # fitted values
    k: int  # mechanism parameters
    k_recal: int  # recalibration parameters (present in both models)
    chi2_recal: float  # recalibration only
    chi2_mech: float  # mechanism + recalibration
    delta_chi2: float
    lr_threshold: float
    delta_bic: float  # BIC(recal) - BIC(mech+recal): > 0 favours the mechanism
    delta_aicc: float
    heldout_rms_before: float | None
    heldout_rms_after: float | None
    heldout_gain: float | None  # fractional drop of held-out RMS (before = as-specified model)
    passes_lr: bool
    passes_bic: bool
    passes_heldout: bool
    # leave-one-case-out prediction (choose.py): chi-square of the left-out fitted cases, the mechanism's
    # with the k ln n penalty (cv_recal: the recalibrated model's, its toes held = its fit); delta_cv: the
    # spec as given minus cv_mech, passes when > 0 (fitted without each case, the mechanism still predicts
    # it better than the spec as given)
    cv_recal: float | None = None
    cv_mech: float | None = None
    delta_cv: float | None = None
    passes_cv: bool = True
    # what the choice ranks on (choose.choice_score): the penalised prediction of the left-out cases that test
    # the mechanism, the fit's chi-square for those that do not; and the BIC (chi-square + k ln n)
    score: float | None = None
    bic: float | None = None
    # the prediction gate (session 14, choose.beats_recalibration): the recalibrated model's leave-one-out
    # chi-square (the zero-parameter explanation: its toes held, so its fit) minus the score; passes when above
    # DELTA_BIC_MIN, the margin the fit must show (a BIC difference with the left-out predictions in the fit's place)
    delta_pred: float | None = None
    passes_pred: bool = True

    @property
    def significant(self) -> bool:
        """Evidence on the fitted cases (the held-out cases only confirm: `passes_heldout`)."""
        return self.passes_lr and self.passes_bic and self.passes_cv and self.passes_pred

    def to_dict(self) -> dict:
        d = asdict(self)
        d["significant"] = self.significant
        return d


def evidence(chi2_recal: float, chi2_mech: float, n: int, k: int, k_recal: int,
             heldout_before: float | None = None, heldout_after: float | None = None) -> Evidence:
    d = chi2_recal - chi2_mech
    thr = lr_threshold(k)
    dbic = bic(chi2_recal, k_recal, n) - bic(chi2_mech, k_recal + k, n)
    daicc = aicc(chi2_recal, k_recal, n) - aicc(chi2_mech, k_recal + k, n)
    gain = None
    if heldout_before is not None and heldout_after is not None and heldout_before > 0:
        gain = 1.0 - heldout_after / heldout_before
    return Evidence(n=n, k=k, k_recal=k_recal, chi2_recal=chi2_recal, chi2_mech=chi2_mech,
                    delta_chi2=d, lr_threshold=thr, delta_bic=float(dbic), delta_aicc=float(daicc),
                    heldout_rms_before=heldout_before, heldout_rms_after=heldout_after,
                    heldout_gain=gain, passes_lr=bool(d > thr), passes_bic=bool(dbic > DELTA_BIC_MIN),
                    passes_heldout=bool(_heldout_ok(heldout_before, heldout_after, gain)))


def _heldout_ok(before, after, gain) -> bool:
    if gain is None:
        return True
    if gain >= HELDOUT_GAIN_MIN:
        return True
    return before <= HELDOUT_NOISE_RMS and after <= before * (1.0 + HELDOUT_WORSEN_MAX)
