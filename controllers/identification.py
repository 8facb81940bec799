"""The healthy input map ``y = B ω² + c`` of every quadrotor, identified from flight data by least squares.

``y = [f, ω̇_x, ω̇_y, ω̇_z]`` are the measured outputs of :func:`.effectiveness.measured_outputs`,
``ω²`` the applied rotor commands; :class:`.effectiveness.EffectivenessEstimator` then tracks the
rotor effectiveness ρ in ``y = B diag(ρ) ω² + c``.  Model-free: data arrays in, a fit out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["InputMapFit", "identify_input_map"]


@dataclass(frozen=True)
class InputMapFit:
    """Least-squares fit of ``y = B ω² + c`` for every quadrotor.

    Attributes
    ----------
    B : (N, 4, 4) array
        Input map (rows: outputs ``[f, ω̇_x, ω̇_y, ω̇_z]``; columns: rotors).
    offset : (N, 4) array
        ``c`` (zeros when fitted without intercept).
    residual_std : (N, 4) array
        Residual standard deviation per output, ``sqrt(SSR / (T − p))``.
    condition : (N,) array
        2-norm condition number of the regressor ``[ω², 1]`` (``(T, p)``).
    B_std : (N, 4, 4) array
        Standard errors of ``B`` (white, homoscedastic residuals).
    offset_std : (N, 4) array
        Standard errors of ``offset`` (zeros without intercept).
    """

    B: np.ndarray
    offset: np.ndarray
    residual_std: np.ndarray
    condition: np.ndarray
    B_std: np.ndarray
    offset_std: np.ndarray


def identify_input_map(Y, U, intercept: bool = True) -> InputMapFit:
    """Fit ``y_t = B u_t + c`` by least squares, separately for each quadrotor.

    Solved through the SVD of each regressor ``X = [U, 1]`` (batched, no normal equations),
    so the condition number comes for free.  Constant commands (pure hover) do *not* identify
    ``B``: with an intercept the ones column is then a combination of the command columns.
    Excite the rotors independently (e.g. small independent dithers about hover).

    Parameters
    ----------
    Y : (N, T, 4) array
        Measured outputs (see :func:`measured_outputs`).
    U : (N, T, 4) array
        Applied (clipped) rotor commands ω², held over each sample interval.
    intercept : bool
        Fit the offset ``c`` as well (default) or force it to zero.

    Returns
    -------
    InputMapFit

    Raises
    ------
    ValueError
        On shape mismatch, too few samples (``T ≤ p``, no residual left), or a rank-deficient
        regressor (smallest singular value ``≤ max(T, p)·eps·σ_max``, numpy's rank rule): the
        data do not excite the map.
    """
    Y, U = np.asarray(Y, dtype=float), np.asarray(U, dtype=float)
    if Y.ndim != 3 or U.ndim != 3 or Y.shape[-1] != 4 or U.shape[-1] != 4 or Y.shape[:2] != U.shape[:2]:
        raise ValueError(f"Y and U must both be (N, T, 4), got {Y.shape} and {U.shape}")
    n, T, _ = U.shape
    X = np.concatenate([U, np.ones((n, T, 1))], axis=-1) if intercept else U
    p = X.shape[-1]
    if T <= p:
        raise ValueError(f"need more samples than unknowns per output: T = {T}, unknowns = {p}")
    Ux, S, Vt = np.linalg.svd(X, full_matrices=False)  # (N,T,p), (N,p), (N,p,p)
    tol = S[:, :1] * max(T, p) * np.finfo(float).eps
    deficient = np.flatnonzero(S[:, -1] <= tol[:, 0])
    if deficient.size:
        raise ValueError(
            f"the regressor [commands{', 1' if intercept else ''}] is rank deficient for quadrotor(s) "
            f"{deficient.tolist()}: the data do not excite the input map (vary the rotors independently)"
        )
    # Θ = V S⁻¹ Uxᵀ Y, (N, p, 4); y = Θᵀ x
    theta = np.einsum("nkp,nk,ntk,nto->npo", Vt, 1.0 / S, Ux, Y)
    resid = Y - X @ theta
    residual_std = np.sqrt((resid**2).sum(axis=1) / (T - p))  # (N, 4)
    xtx_inv_diag = np.einsum("nkp,nk->np", Vt**2, 1.0 / S**2)  # diag (XᵀX)⁻¹, (N, p)
    theta_std = np.sqrt(xtx_inv_diag)[:, :, None] * residual_std[:, None, :]  # (N, p, 4)
    B = np.transpose(theta[:, :4, :], (0, 2, 1)).copy()
    B_std = np.transpose(theta_std[:, :4, :], (0, 2, 1)).copy()
    if intercept:
        offset, offset_std = theta[:, 4, :].copy(), theta_std[:, 4, :].copy()
    else:
        offset, offset_std = np.zeros((n, 4)), np.zeros((n, 4))
    return InputMapFit(B, offset, residual_std, S[:, 0] / S[:, -1], B_std, offset_std)
