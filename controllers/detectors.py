"""The fault detectors of ``realloc``: a threshold on the upper confidence level, or a CUSUM test.

Both read the effectiveness estimator (:class:`.effectiveness.EffectivenessEstimator`): its
estimate ``ρ̂_k`` of rotor *j* and that estimate's standard error ``σ_k``
(:func:`.kernels.confidence_of`).  Both raise a flag only after their alarm condition has held
for a hold time, and clear it with hysteresis (:func:`.kernels.detector_update`).

* ``threshold`` (:class:`FaultDetector`): the flag rises when the upper
  confidence level ``ρ̂_k + c σ_k`` stays below ``1 − threshold`` for ``dwell`` seconds.
* ``cusum`` (:class:`CusumDetector`): a one-sided, downward cumulative-sum test (Page 1954;
  Basseville & Nikiforov 1993, §2.2) on the normalised shortfall of the estimate.

**The CUSUM test.**  Write the normalised shortfall of sample *k* as
``x_k = (1 − ρ̂_k − ν) / σ_k``.  Healthy (ρ = 1), ``ρ̂_k`` scatters about 1 with standard error
``σ_k`` and a bias from what the input map leaves out (drag, wind, the lag of the rotors) that
``ν`` (the *drift allowance*, in units of ρ) absorbs: ``x_k`` has mean ≤ 0 and unit variance.
After a loss ``δ`` (ρ = 1 − δ) its mean is ``μ₁ = (δ − ν)/σ``.  For a Gaussian shift of the
mean from 0 to ``μ₁`` the log-likelihood ratio of one sample is ``μ₁ (x_k − μ₁/2)``, and Page's
test accumulates it with a floor at zero; divided by ``μ₁``::

    s_k = max(0, s_{k−1} + x_k − κ),   s_0 = 0,

with the *reference value* ``κ = μ₁/2`` (half the shift to be detected, in units of σ): below
``κ`` the statistic drifts down, above it the statistic climbs at ``x̄ − κ`` per sample.  An
alarm is ``s_k > h``.  For i.i.d. ``x_k ~ N(μ, 1)`` Siegmund's approximation (Siegmund 1985,
*Sequential Analysis*, ch. II; Basseville & Nikiforov 1993, §5.2) gives the average run length
from ``s_0 = 0``::

    ARL(μ) ≈ (exp(−2Δb) + 2Δb − 1) / (2Δ²),   Δ = μ − κ,   b = h + 1.166   (b² at Δ = 0),

e.g. ``κ = 0.5, h = 4``: 338 samples healthy (μ = 0), and for a shift ``Δ > 0`` Wald's identity
bounds the delay by ``(h + E[overshoot]) / Δ`` (the floor only shortens it).  Here the
``x_k`` are not independent: ``ρ̂_k`` is an exponentially weighted mean over about
``T_f / dt`` samples, so the healthy ARL is far shorter than the formula's and ``h`` is set by
replaying healthy flights (``quadsim calibrate-detector``), not from the formula.

The alarm, like PX4's motor-failure check (``MOTFAIL_TIME``), must hold: the flag rises at the
first sample at which ``s > h`` has held for ``hold`` seconds, and it clears when
``s ≤ release_ratio · h`` (after the rotor recovers, in ``(s − release_ratio·h)/κ`` samples).
A sample without information (an unexcited rotor: ``σ_k`` large, ``x_k ≈ 0``) lets ``s`` decay.

**Isolation.**  After a loss on one rotor the estimator's error spreads to the others for a
few tens of milliseconds (the opposite rotor's ρ̂ dips to 0.82 after a loss to 0.1 on the
paper's airframe, to 0.62 after a loss to 0.6 on the F450 with its motor lag), enough for its
own statistic to pass an ``h`` set on healthy flights.  With ``isolate`` (the default) the
test names at most one rotor per quadrotor, the one with the largest ``s``: of the four
single-rotor hypotheses the likeliest, as a generalised likelihood ratio over them would
(Basseville & Nikiforov 1993, §7.2).  Two losses on one quadrotor then flag only the worse.
The test *arms* ``arm`` seconds into the flight (PX4 checks its motors only in flight): before
that the estimator is still converging from its prior ``ρ̂ = 1`` through the take-off
transient, whose estimates say nothing about the rotors (on ``realistic_triangle`` the
healthy ρ̂ averages 0.75–0.83 over the first 0.5 s and 0.98–0.99 after it).

Model-free: arrays in, arrays out.  :func:`detect` is the step the compiled chain calls
(:func:`.formation_kernels.effectiveness_chain`), for either kind.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .jit import compiled
from .kernels import confidence_of, detector_update

__all__ = [
    "THRESHOLD", "CUSUM", "DETECTOR_KINDS", "CusumLaw", "RotorFlags", "FaultDetector", "CusumDetector", "cusum_update", "cusum_detect",
    "detect",
]  # fmt: skip

#: Detector kinds of the compiled chain (``EffectivenessLaw.detector_kind``).
THRESHOLD, CUSUM = 0, 1
#: The scenario's names of the kinds.
DETECTOR_KINDS = {"threshold": THRESHOLD, "cusum": CUSUM}


class CusumLaw(NamedTuple):
    """Constants of the CUSUM test (:func:`cusum_detect`).

    Attributes
    ----------
    drift : ν, the bias of a healthy ρ̂ that counts as no evidence (units of ρ, ≥ 0)
    reference : κ, the reference value (units of σ, > 0): half the normalised shift to detect
    h : the alarm threshold on s (> 0)
    hold : seconds ``s > h`` must hold before the flag rises (≥ 0)
    release_ratio : the flag clears at ``s ≤ release_ratio · h`` (0 ≤ release_ratio < 1)
    arm : the test starts at this time [s] (≥ 0); before it ``s`` stays 0 and no flag rises
    isolate : one rotor per quadrotor: only the rotor with the largest ``s`` of its quadrotor can be flagged
    """

    drift: float
    reference: float
    h: float
    hold: float
    release_ratio: float
    arm: float
    isolate: bool


def check_cusum(law: CusumLaw) -> CusumLaw:
    """``law`` with float fields, or ValueError naming the field out of range."""
    law = CusumLaw(*(float(x) for x in law[:6]), bool(law.isolate))
    if not law.drift >= 0:
        raise ValueError(f"drift must be >= 0, got {law.drift}")
    if not law.reference > 0:
        raise ValueError(f"reference must be > 0, got {law.reference}")
    if not law.h > 0:
        raise ValueError(f"h must be > 0, got {law.h}")
    if not law.hold >= 0:
        raise ValueError(f"hold must be >= 0, got {law.hold}")
    if not 0 <= law.release_ratio < 1:
        raise ValueError(f"release_ratio must lie in [0, 1), got {law.release_ratio}")
    if not law.arm >= 0:
        raise ValueError(f"arm must be >= 0, got {law.arm}")
    return law


@compiled
def cusum_update(law, statistic, rho, std):
    """``s ← max(0, s + (1 − ρ̂ − ν)/σ − κ)`` for every quadrotor and rotor, in place.

    ``statistic``, ``rho``, ``std`` are ``(N, 4)``; ``law`` a :class:`CusumLaw`.  A sample whose
    σ is not positive, or whose increment is NaN, adds nothing but ``−κ`` (no information).
    """
    for q in range(statistic.shape[0]):
        for j in range(4):
            sd = std[q, j]
            x = (1.0 - rho[q, j] - law.drift) / sd if sd > 0.0 else 0.0
            if x != x:
                x = 0.0
            s = statistic[q, j] + x - law.reference
            statistic[q, j] = s if s > 0.0 else 0.0


@compiled
def cusum_detect(law, statistic, flags, above_since, first, t, rho, std):
    """One CUSUM sample at time ``t`` (:func:`cusum_update`), then the held alarm with hysteresis, in place.

    The flags are :func:`.kernels.detector_update` on ``−s`` with levels ``−h`` (raise) and
    ``−release_ratio·h`` (clear): up once ``s > h`` has held for ``hold`` seconds, down at
    ``s ≤ release_ratio·h``; ``above_since`` the time ``s`` last rose above ``h`` (NaN while below),
    ``first`` each rotor's first raise time (NaN until then).  Before ``law.arm`` nothing changes.
    With ``law.isolate`` a rotor whose ``s`` is not its quadrotor's largest (the first of equals)
    is tested as ``s = 0``: it is not flagged, and a flag it had clears.
    """
    if t < law.arm:
        return
    cusum_update(law, statistic, rho, std)
    negated = np.empty_like(statistic)
    for q in range(statistic.shape[0]):
        top = 0
        for j in range(1, 4):
            if statistic[q, j] > statistic[q, top]:
                top = j
        for j in range(4):
            negated[q, j] = -statistic[q, j] if (j == top or not law.isolate) else 0.0
    detector_update(flags, above_since, first, t, negated, -law.h, -law.release_ratio * law.h, law.hold)


@compiled
def detect(law, state, t):
    """The detector step of :func:`.formation_kernels.effectiveness_chain`, in place, for either kind.

    ``law`` is an :class:`.formation_plan.EffectivenessLaw`, ``state`` an
    :class:`.formation_plan.EffectivenessState` whose ``rho``, ``P``, ``resid_var`` hold this
    sample's estimate.  ``threshold``: ``state.statistic`` ← the upper confidence level
    ``ρ̂ + confidence_sigmas · σ`` and :func:`.kernels.detector_update` on it; ``cusum``:
    :func:`cusum_detect` on ``ρ̂`` and ``σ`` (``state.statistic`` is ``s``).
    """
    rho, P, resid_var, stat = state.rho, state.P, state.resid_var, state.statistic
    n = rho.shape[0]
    if law.detector_kind == CUSUM:
        std = np.empty((n, 4))
        for i in range(n):
            for j in range(4):
                std[i, j] = confidence_of(P[i, j, j], resid_var[i], law.lam)
        cusum_detect(law.cusum, stat, state.flags, state.below_since, state.first, t, rho, std)
    else:
        for i in range(n):
            for j in range(4):
                stat[i, j] = rho[i, j] + law.confidence_sigmas * confidence_of(P[i, j, j], resid_var[i], law.lam)
        detector_update(state.flags, state.below_since, state.first, t, stat, law.raise_level, law.clear_level, law.dwell)


class RotorFlags:
    """The state both detectors keep per rotor, ``(N, 4)`` each: the flags, since when the test has been
    past its raise level (``since``, NaN when not), the first raise time (NaN until then) and the
    statistic last tested; a compiled step updates them in place (:attr:`buffers`, :attr:`statistic`)."""

    n: int

    def _clear(self, statistic: float) -> None:
        self._flags = np.zeros((self.n, 4), dtype=bool)
        self._since = np.full((self.n, 4), np.nan)
        self._first = np.full((self.n, 4), np.nan)
        self._statistic = np.full((self.n, 4), statistic)

    @property
    def buffers(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The live state ``(flags, since, first)``, each ``(N, 4)``, that a compiled step updates in place."""
        return self._flags, self._since, self._first

    @property
    def statistic(self) -> np.ndarray:
        """The live statistic last tested, ``(N, 4)`` (a compiled step writes it in place)."""
        return self._statistic

    @property
    def flags(self) -> np.ndarray:
        """Current flags, ``(N, 4)`` bool (a copy)."""
        return self._flags.copy()

    @property
    def first_detection_time(self) -> np.ndarray:
        """Time of each rotor's first raise, ``(N, 4)``, NaN where never raised."""
        return self._first.copy()


class FaultDetector(RotorFlags):
    """Per-rotor fault flags from ρ̂ with a dwell time and hysteresis, ``(N, 4)`` bool.

    A flag is raised when ρ̂_j < ``1 − threshold`` at every sample of a stretch lasting at least
    ``dwell`` seconds (first sample below at ``t_b``: raised at the first ``t ≥ t_b + dwell``),
    and cleared only when ρ̂_j > ``1 − threshold·release_ratio``.  Between the two levels the
    flag keeps its state, so an estimate hovering around ``1 − threshold`` does not chatter.
    The first raise time per rotor is kept (NaN if never).

    Defaults and why:

    * ``threshold = 0.15``: a healthy ρ̂ scatters with the estimator's standard error
      (:attr:`.effectiveness.EffectivenessEstimator.confidence`, a few 0.01 for reasonable sensor noise and
      ``T_f ≈ 0.1 s``) and is biased by input-map errors of a few percent; 0.15 is ≥ 5 such
      standard deviations above that bias, so false alarms are negligible (< 1e-6 per
      sample for Gaussian scatter).  A loss below ~15 % is also not worth naming: a rotor at
      85 % needs only ~18 % more command, well inside the actuator range, and the baseline
      controller's integral/compensator action absorbs it.  Check ``confidence < threshold/5``
      for the sensors at hand.
    * ``dwell = 0.05 s`` (10 samples at 200 Hz): rejects short excursions — the transients of
      saturation, touchdown or an estimate re-converging after a long unexcited stretch —
      while being short compared with how fast a quadrotor with a failed rotor diverges in
      attitude (a few tenths of a second).  The detection delay of a step fault is the
      estimator's lag to cross ``1 − threshold`` (``≈ T_f ln((1 − ρ)/(1 − threshold − ρ))``
      for a step to ρ) plus ``dwell``.
    * ``release_ratio = 0.5``: a flag clears only at ρ̂ > 0.925 — halfway back to healthy.

    Parameters
    ----------
    n_quads : int
        Team size N.
    threshold : float
        Relative loss that counts as a fault (0 < threshold < 1).
    dwell : float
        Seconds ρ̂ must stay below ``1 − threshold`` before the flag is raised (≥ 0).
    release_ratio : float
        Clear level as a fraction of the threshold, ``0 ≤ release_ratio < 1``.
    """

    def __init__(self, n_quads: int, threshold: float = 0.15, dwell: float = 0.05, release_ratio: float = 0.5):
        if not 0 < threshold < 1:
            raise ValueError(f"threshold must lie in (0, 1), got {threshold}")
        if not dwell >= 0:
            raise ValueError(f"dwell must be >= 0, got {dwell}")
        if not 0 <= release_ratio < 1:
            raise ValueError(f"release_ratio must lie in [0, 1), got {release_ratio}")
        self.n = int(n_quads)
        self.threshold, self.dwell, self.release_ratio = float(threshold), float(dwell), float(release_ratio)
        self.raise_level = 1.0 - self.threshold
        self.clear_level = 1.0 - self.threshold * self.release_ratio
        self.reset()

    def reset(self) -> None:
        """All flags down, no detection recorded."""
        self._clear(statistic=1.0)

    def update(self, t: float, rho_hat) -> np.ndarray:
        """Process the estimate (or its upper confidence level) at time ``t`` [s]; returns the flags ``(N, 4)`` (a copy)."""
        rho_hat = np.ascontiguousarray(rho_hat, dtype=float)
        if rho_hat.shape != (self.n, 4):
            raise ValueError(f"rho_hat must be ({self.n}, 4), got {rho_hat.shape}")
        self._statistic[:] = rho_hat
        detector_update(self._flags, self._since, self._first, float(t), rho_hat, self.raise_level, self.clear_level, self.dwell)
        return self._flags.copy()


class CusumDetector(RotorFlags):
    """Per-rotor CUSUM fault flags from ρ̂ and its standard error, ``(N, 4)`` bool (the numpy form of :func:`cusum_detect`).

    Parameters
    ----------
    n_quads : int
        Team size N.
    law : CusumLaw
        ν, κ, h, the hold time and the release ratio (see the module's notes).
    """

    def __init__(self, n_quads: int, law: CusumLaw):
        self.n = int(n_quads)
        self.law = check_cusum(law)
        self.reset()

    def reset(self) -> None:
        """Statistic 0, all flags down, no detection recorded."""
        self._clear(statistic=0.0)

    def update(self, t: float, rho_hat, std) -> np.ndarray:
        """Process the estimate ``rho_hat`` and its standard error ``std`` (each ``(N, 4)``) at time ``t`` [s]; the flags (a copy)."""
        rho_hat = np.ascontiguousarray(rho_hat, dtype=float)
        std = np.ascontiguousarray(std, dtype=float)
        if rho_hat.shape != (self.n, 4) or std.shape != (self.n, 4):
            raise ValueError(f"rho_hat and std must be ({self.n}, 4), got {rho_hat.shape} and {std.shape}")
        cusum_detect(self.law, self._statistic, self._flags, self._since, self._first, float(t), rho_hat, std)
        return self._flags.copy()
