"""TLS-ESPRIT: damped complex exponentials from a uniform real record.

Model: x[n] = sum_k Re(c_k z_k^n) + noise, z_k = exp((-sigma_k + i w_k) / fs).

* The signal subspace is spanned by the leading eigenvectors of H H^T, H the
  L x (N-L+1) Hankel matrix of the record. Squaring the Hankel matrix and
  asking LAPACK for the top ``p_max`` eigenpairs only is ~5x faster than a
  thin SVD of H and loses nothing that matters here (the signal eigenvalues
  stand orders of magnitude above round-off).
* Shift invariance U[1:] ~ U[:-1] Psi is solved in the total-least-squares
  sense (Roy & Kailath 1989); the poles are the eigenvalues of Psi. Psi is
  real, so the poles come in exact conjugate pairs.
* Amplitudes and phases follow by linear least squares on a real basis
  (r^n cos(theta n), r^n sin(theta n) per pair; r^n per real pole).
* The model order is the one of smallest BIC, N_eff ln(RSS/N) + 2 p ln N_eff
  (p complex poles carry 2p real parameters), over even orders between a
  floor (from the count of clear spectral peaks) and a cap; N_eff = N times
  the filtered fraction of the band, since band-limited noise samples are
  not independent.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg as sla


@dataclass(frozen=True, eq=False)
class PoleFit:
    """Poles in the upper half plane (pairs) and on the real axis, fitted."""

    order: int  # complex poles in the model, conjugates included
    poles: np.ndarray  # z_k, Im(z_k) >= 0
    amplitudes: np.ndarray  # complex c_k: the k-th term is Re(c_k z_k^n)
    residual: np.ndarray  # record minus model
    bic: float


def hankel_rows(n_samples: int, max_rows: int) -> int:
    # L ~ N/3 is close to the variance optimum of ESPRIT for damped signals;
    # the cap bounds the cost (eigh of an L x L matrix) for long records.
    return int(max(8, min(n_samples // 3, max_rows)))


def signal_subspace(x: np.ndarray, p_max: int, rows: int) -> np.ndarray:
    """Leading ``p_max`` left singular vectors of the Hankel matrix, strongest first."""
    h = sla.hankel(x[:rows], x[rows - 1 :])
    c = h @ h.T
    _, u = sla.eigh(c, subset_by_index=[rows - p_max, rows - 1], driver="evr")
    return u[:, ::-1]


def tls_esprit(u: np.ndarray) -> np.ndarray:
    """Poles from a signal subspace basis ``u`` (rows x p), TLS shift invariance."""
    p = u.shape[1]
    z = np.hstack([u[:-1], u[1:]])
    _, _, vh = np.linalg.svd(z, full_matrices=False)
    v = vh.T
    psi = -v[:p, p:] @ np.linalg.inv(v[p:, p:])
    return np.linalg.eigvals(psi)


def fit_amplitudes(x: np.ndarray, poles: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares amplitudes on the real basis; (upper poles, c_k, residual)."""
    upper = poles[poles.imag >= 0.0]
    n = np.arange(x.size)
    with np.errstate(over="ignore", invalid="ignore"):
        zn = np.exp(np.outer(n, np.log(upper.astype(complex))))
    pair = upper.imag > 0.0
    basis = np.hstack([zn.real, -zn[:, pair].imag])
    if not np.all(np.isfinite(basis)):
        # A strongly growing spurious pole overflows; it cannot be part of a
        # free decay, so it is dropped rather than allowed to poison the fit.
        ok = np.all(np.isfinite(zn), axis=0)
        return fit_amplitudes(x, np.concatenate([upper[ok], np.conj(upper[ok & pair])]))
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    c = coef[: upper.size].astype(complex)
    c[pair] += 1j * coef[upper.size :]
    # Re((a + i b)(cos + i sin)) = a cos - b sin, matching the -Im column.
    residual = x - basis @ coef
    return upper, c, residual


def fit_order(x: np.ndarray, u: np.ndarray, order: int, n_eff: float) -> PoleFit:
    poles = tls_esprit(u[:, :order])
    upper, c, residual = fit_amplitudes(x, poles)
    rss = max(float(residual @ residual), 1e-300)
    bic = n_eff * np.log(rss / x.size) + 2.0 * order * np.log(n_eff)
    return PoleFit(order=order, poles=upper, amplitudes=c, residual=residual, bic=float(bic))


def esprit(x: np.ndarray, *, min_order: int, max_order: int, max_rows: int, band_fraction: float) -> PoleFit:
    """BIC-selected TLS-ESPRIT fit of ``x`` (module docstring)."""
    rows = hankel_rows(x.size, max_rows)
    p_max = int(min(max_order, rows - 2))
    p_min = int(min(max(2, min_order), p_max))
    p_max -= (p_max - p_min) % 2
    u = signal_subspace(x, p_max, rows)
    n_eff = max(x.size * band_fraction, 2.0)
    best: PoleFit | None = None
    for order in range(p_min, p_max + 1, 2):
        fit = fit_order(x, u, order, n_eff)
        if best is None or fit.bic < best.bic:
            best = fit
    assert best is not None
    return best
