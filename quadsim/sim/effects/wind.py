"""Wind: a constant mean wind plus Dryden turbulence, MIL-F-8785C low-altitude form.

Turbulence model (MIL-F-8785C, §3.7.2–3.7.3, altitudes h below 1000 ft)
---------------------------------------------------------------------
The spec works in feet; ``W20`` is the mean wind speed at 20 ft (6 m).  With ``h`` in ft::

    L_w = h,            L_u = L_v = h / (0.177 + 0.000823 h)^1.2           [ft]
    σ_w = 0.1 W20,      σ_u = σ_v = σ_w / (0.177 + 0.000823 h)^0.4

valid for 10 ft ≤ h ≤ 1000 ft (outside it, ``h`` is clamped to that interval, as the
common implementations do).  The gust axes of the low-altitude model follow the mean
wind: ``u`` along the horizontal mean wind, ``v`` horizontal across it, ``w`` vertical.

The Dryden spectra, one-sided in the circular frequency ω [rad/s] (∫₀^∞ Φ dω = σ²), for
a vehicle moving through the frozen turbulence field at airspeed ``V``::

    Φ_u(ω) = σ_u² (2 L_u / (π V)) / (1 + (L_u ω / V)²)
    Φ_v(ω) = σ_v² (L_v / (π V)) (1 + 3 (L_v ω / V)²) / (1 + (L_v ω / V)²)²      (Φ_w alike)

and their shaping filters, driven by white noise of unit one-sided PSD::

    H_u(s) = σ_u √(2 L_u / (π V)) / (1 + (L_u/V) s)
    H_v(s) = σ_v √(L_v / (π V)) (1 + √3 (L_v/V) s) / (1 + (L_v/V) s)²           (H_w alike)

Their autocorrelations are the Dryden ones, ``σ² exp(−Vτ/L)`` along the wind and
``σ² exp(−Vτ/L)(1 − Vτ/(2L))`` across it.

Airspeed through the field (Taylor's frozen-turbulence hypothesis)
-------------------------------------------------------------------
The spec's ``V`` is the aircraft's speed through the air.  A hovering quadrotor has none
of its own; the mean wind carries the frozen field past it instead, so the default is
``V = |mean wind|``, floored at ``min_airspeed`` (the spectra degenerate as V → 0).  ``V``
is fixed when the model is built; it is not updated with the vehicle's motion.

Discretisation: exact
---------------------
Each filter is written as a two-state linear SDE ``dx = A x dt + B dW`` (``H_u`` as
``σ_u √(2L_u/(πV)) (1 + a s)/(1 + a s)²``, a = L/V, so that all three axes share one
form) and advanced over the step ``h`` with the exact transition ``Φ = exp(A h)`` and the
exact noise covariance ``Q = ∫₀^h exp(A s) B Bᵀ exp(Aᵀ s) ds`` (Van Loan's method).  The
state starts in its stationary distribution (continuous Lyapunov equation), so the sampled
gusts have, at every sample time, exactly the joint distribution of the continuous
process: their spectrum is the continuous one folded (aliased) about the Nyquist frequency.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm, solve_continuous_lyapunov

FT = 0.3048  # m per ft
_H_MIN_FT, _H_MAX_FT = 10.0, 1000.0


def dryden_low_altitude(altitude, wind_speed_6m) -> tuple[np.ndarray, np.ndarray]:
    """Length scales and intensities of MIL-F-8785C's low-altitude Dryden model.

    Parameters
    ----------
    altitude : float or array_like, shape (N,)
        Height above ground [m]; clamped to [10 ft, 1000 ft] = [3.048 m, 304.8 m].
    wind_speed_6m : float or array_like, shape (N,)
        Mean wind speed W20 at 20 ft (6.096 m) [m/s].

    Returns
    -------
    length : ndarray, shape (..., 3)
        (L_u, L_v, L_w) [m].
    sigma : ndarray, shape (..., 3)
        (σ_u, σ_v, σ_w) [m/s].
    """
    h = np.clip(np.asarray(altitude, dtype=float) / FT, _H_MIN_FT, _H_MAX_FT)
    w20 = np.asarray(wind_speed_6m, dtype=float)
    h, w20 = np.broadcast_arrays(h, w20)
    base = 0.177 + 0.000823 * h
    l_uv = h / base**1.2 * FT
    length = np.stack([l_uv, l_uv, h * FT], axis=-1)
    s_w = 0.1 * w20
    s_uv = s_w / base**0.4
    sigma = np.stack([s_uv, s_uv, s_w], axis=-1)
    return length, sigma


def dryden_psd(freq_hz, sigma, length, airspeed, axis: str) -> np.ndarray:
    """One-sided Dryden PSD in [(m/s)²/Hz] at ``freq_hz`` (∫₀^∞ S df = σ²).

    ``S(f) = 2π Φ(2π f)`` with Φ of the module docstring; ``axis`` is ``"u"`` (along the
    wind) or ``"v"``/``"w"`` (transverse).
    """
    f = np.asarray(freq_hz, dtype=float)
    x = length * 2.0 * np.pi * f / airspeed  # L ω / V
    if axis == "u":
        phi = sigma**2 * (2.0 * length / (np.pi * airspeed)) / (1.0 + x**2)
    elif axis in ("v", "w"):
        phi = sigma**2 * (length / (np.pi * airspeed)) * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2
    else:
        raise ValueError(f"axis must be 'u', 'v' or 'w', got {axis!r}")
    return 2.0 * np.pi * phi


def _filter(sigma: float, length: float, airspeed: float, transverse: bool):
    """(A, B, C) of one shaping filter, input: a unit Wiener process (δ-correlated dW/dt)."""
    a = length / airspeed
    beta = np.sqrt(3.0) if transverse else 1.0
    gain = sigma * np.sqrt((1.0 if transverse else 2.0) * length / (np.pi * airspeed))
    # H(s) = gain (β a s + 1) / (a s + 1)², controllable canonical form of (b1 s + b0)/(s² + a1 s + a0)
    A = np.array([[0.0, 1.0], [-1.0 / a**2, -2.0 / a]])
    C = gain * np.array([1.0 / a**2, beta / a])
    # unit one-sided PSD input = √π × a unit δ-correlated noise (whose one-sided PSD in ω is 1/π)
    B = np.array([0.0, np.sqrt(np.pi)])
    return A, B, C


def _psd_sqrt(Q: np.ndarray) -> np.ndarray:
    """S with S Sᵀ = Q for a symmetric positive semi-definite Q."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.maximum(w, 0.0))


def _discretise(A, B, h):
    """Exact (Φ, Q) of dx = A x dt + B dW over h (Van Loan)."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = np.outer(B, B)
    M[n:, n:] = A.T
    E = expm(M * h)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return Phi, Q


class DrydenWind:
    """Constant wind plus Dryden gusts for each quadrotor of a team, one (3,) vector each per step.

    Parameters
    ----------
    n_quads : int
        N.
    dt : float
        Step h [s] between successive wind samples.
    rng : numpy.random.Generator
        Source of the white noise (and of the initial stationary state).  Same seed, same
        gusts; the model uses no other randomness.
    mean_wind : array_like, shape (3,) or (N, 3)
        Constant wind, world frame [m/s] (where the air goes: a wind *from* the west is +x).
    altitude : float or array_like, shape (N,)
        Height above ground for the length scales and intensities [m].
    wind_speed_6m : float or array_like, optional
        W20 [m/s], the mean wind speed at 6 m that sets the intensities; default the
        horizontal speed of ``mean_wind``.
    airspeed : float or array_like, optional
        Speed V through the frozen field [m/s]; default ``|mean_wind|`` (Taylor).
    min_airspeed : float
        Floor on V [m/s].
    gusts : bool
        False: the constant wind alone (the filters are still built, nothing is drawn).

    Attributes
    ----------
    length, sigma : ndarray, shape (N, 3)
        (L_u, L_v, L_w) [m] and (σ_u, σ_v, σ_w) [m/s].
    airspeed_used : ndarray, shape (N,)
        V [m/s].
    axes : ndarray, shape (N, 3, 3)
        Columns: the u, v, w gust directions in the world frame.
    """

    def __init__(
        self,
        n_quads: int,
        dt: float,
        rng: np.random.Generator,
        mean_wind=(0.0, 0.0, 0.0),
        altitude=10.0,
        wind_speed_6m=None,
        airspeed=None,
        min_airspeed: float = 1.0,
        gusts: bool = True,
    ):
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (e.g. np.random.default_rng(seed))")
        n = int(n_quads)
        self.n_quads, self.dt, self.rng, self.gusts_on = n, float(dt), rng, bool(gusts)
        self.mean_wind = np.broadcast_to(np.asarray(mean_wind, dtype=float), (n, 3)).copy()
        horizontal = np.linalg.norm(self.mean_wind[:, :2], axis=1)
        w20 = horizontal if wind_speed_6m is None else np.broadcast_to(np.asarray(wind_speed_6m, float), (n,))
        self.length, self.sigma = (np.broadcast_to(x, (n, 3)).copy() for x in dryden_low_altitude(np.broadcast_to(altitude, (n,)), w20))
        v = np.linalg.norm(self.mean_wind, axis=1) if airspeed is None else np.broadcast_to(np.asarray(airspeed, float), (n,))
        self.airspeed_used = np.maximum(v, min_airspeed)
        # gust axes: u along the horizontal mean wind (world x where there is none), w up
        chi = np.where(horizontal > 0, np.arctan2(self.mean_wind[:, 1], self.mean_wind[:, 0]), 0.0)
        c, s = np.cos(chi), np.sin(chi)
        z, o = np.zeros(n), np.ones(n)
        self.axes = np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], axis=-1)
        # per quadrotor and axis: transition, noise square root, output row, stationary square root
        self._Phi = np.zeros((n, 3, 2, 2))
        self._S = np.zeros((n, 3, 2, 2))
        self._C = np.zeros((n, 3, 2))
        self._P_sqrt = np.zeros((n, 3, 2, 2))
        cache: dict[tuple, tuple] = {}
        for i in range(n):  # construction only; the per-step update is vectorised
            for k in range(3):
                key = (self.sigma[i, k], self.length[i, k], self.airspeed_used[i], k > 0)
                if key not in cache:
                    A, B, C = _filter(*key)
                    Phi, Q = _discretise(A, B, self.dt)
                    P = solve_continuous_lyapunov(A, -np.outer(B, B))
                    cache[key] = (Phi, _psd_sqrt(Q), C, _psd_sqrt(P))
                self._Phi[i, k], self._S[i, k], self._C[i, k], self._P_sqrt[i, k] = cache[key]
        self._x = np.zeros((n, 3, 2))
        self.reset()

    def reset(self) -> np.ndarray:
        """Draw the filter states from their stationary distribution; returns the wind now ``(N, 3)``."""
        if self.gusts_on:
            self._x = np.einsum("nkij,nkj->nki", self._P_sqrt, self.rng.standard_normal((self.n_quads, 3, 2)))
        else:
            self._x = np.zeros((self.n_quads, 3, 2))
        return self.current()

    def gusts_uvw(self) -> np.ndarray:
        """Present gusts in the gust axes (u, v, w) ``(N, 3)`` [m/s]."""
        return np.einsum("nki,nki->nk", self._C, self._x)

    def current(self) -> np.ndarray:
        """Present wind, world frame ``(N, 3)`` [m/s]: mean plus gusts."""
        return self.mean_wind + np.einsum("nij,nj->ni", self.axes, self.gusts_uvw())

    def step(self) -> np.ndarray:
        """Advance by ``dt``; returns the wind at the new time, world frame ``(N, 3)`` [m/s]."""
        if self.gusts_on:
            noise = self.rng.standard_normal((self.n_quads, 3, 2))
            self._x = np.einsum("nkij,nkj->nki", self._Phi, self._x) + np.einsum("nkij,nkj->nki", self._S, noise)
        return self.current()

    def sample(self, n_steps: int) -> np.ndarray:
        """``n_steps`` successive :meth:`step` results, shape ``(n_steps, N, 3)``."""
        out = np.empty((int(n_steps), self.n_quads, 3))
        for t in range(int(n_steps)):
            out[t] = self.step()
        return out
