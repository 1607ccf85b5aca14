"""Normal equations of the whitened, weighted leg residuals, exploiting their block structure.

For sample n the whitened weighted residual is ``b_n = M_n r_n`` (6,), with
``M_n = diag(sqrt(w_n)) W_n``. Leg i's raw residual depends on its own
parameter block only, ``d r_{n,i} / d theta_i = G_{n,i}`` (k,), and on the
registration tangents through ``P_n`` (6, p). The Jacobian of ``b_n`` is
therefore ``A_n = [M_n[:, i] G_{n,i} for each leg i | M_n P_n]``; it is never
formed: ``A^T A`` and ``A^T b`` are accumulated from ``C_n = M_n^T M_n`` and
``G``, which costs ``O(N 6 (6k)^2 / 6)`` instead of ``O(N 6 (6k)^2)`` and no
``N x 6 x 6k`` array. Unknowns are ordered ``[theta (6k), tangents (p)]``.
"""

from __future__ import annotations

import numpy as np

from kinematics.parameters import N_LEGS

CHUNK = 1024


def normal_equations(
    M: np.ndarray, G: np.ndarray, P: np.ndarray | None, b: np.ndarray, chunk: int = CHUNK
) -> tuple[np.ndarray, np.ndarray]:
    """``H = A^T A`` and ``g = A^T b`` of the block-structured Jacobian (see the module docstring).

    Args:
        M: (N, 6, 6) weighted whitening matrices.
        G: (N, 6, k) per-leg raw Jacobians ``d r_i / d theta_i``.
        P: (N, 6, p) raw Jacobian with respect to the registration tangents, or None (p = 0).
        b: (N, 6) whitened weighted residuals ``M r``.
        chunk: samples per pass (temporaries stay in cache: 3x faster than one pass at 100,000 samples).

    Returns:
        ((6k + p, 6k + p) H, (6k + p,) g), in the units of the unknowns (1/mm^2, ...).
    """
    n, _, k = G.shape
    p = 0 if P is None else P.shape[2]
    m = N_LEGS * k
    H = np.zeros((m + p, m + p))
    g = np.zeros(m + p)
    for start in range(0, n, chunk):
        rows = slice(start, start + chunk)
        Mc, Gc, bc = M[rows], G[rows], b[rows]
        Mt = np.swapaxes(Mc, 1, 2)
        C = Mt @ Mc  # (c, 6, 6)
        Mb = (Mt @ bc[:, :, None])[:, :, 0]  # (c, 6): M^T b
        count = Gc.shape[0]
        for i in range(N_LEGS):
            block = slice(k * i, k * (i + 1))
            weighted = (C[:, i, :, None] * Gc).reshape(count, m)  # C[n, i, j] G[n, j, b]
            H[block, :m] += Gc[:, i, :].T @ weighted
            g[block] += Gc[:, i, :].T @ Mb[:, i]
        if P is not None:
            Ap = Mc @ P[rows]  # (c, 6, p)
            MtAp = Mt @ Ap  # (c, 6, p)
            H[:m, m:] += np.einsum("nia,niq->iaq", Gc, MtAp).reshape(m, p)
            H[m:, m:] += np.einsum("ncq,ncs->qs", Ap, Ap)
            g[m:] += np.einsum("ncq,nc->q", Ap, bc)
    if P is not None:
        H[m:, :m] = H[:m, m:].T
    return 0.5 * (H + H.T), g


def apply_jacobian(W: np.ndarray, G: np.ndarray, P: np.ndarray | None, delta: np.ndarray) -> np.ndarray:
    """(N, 6) change ``W (dr/dx) delta`` of the unweighted whitened residuals for a step ``delta`` (6k + p,)."""
    k = G.shape[2]
    legs = delta[: N_LEGS * k].reshape(N_LEGS, k)
    dr = np.einsum("nia,ia->ni", G, legs)
    if P is not None:
        dr = dr + P @ delta[N_LEGS * k :]
    return (W @ dr[:, :, None])[:, :, 0]


def dense_jacobian(M: np.ndarray, G: np.ndarray, P: np.ndarray | None) -> np.ndarray:
    """(N, 6, 6k + p) Jacobian ``A_n = M_n [blockdiag(G_n), P_n]`` itself: leg i's residual depends on its own k
    columns, so ``(M_n blockdiag(G_n))[r, i k + a] = M[n, r, i] G[n, i, a]``, one product without the (N, 6, 6, k)
    block-diagonal array."""
    n, _, k = G.shape
    A = (M[:, :, :, None] * G[:, None, :, :]).reshape(n, N_LEGS, N_LEGS * k)
    if P is not None:
        A = np.concatenate([A, M @ P], axis=2)
    return A


def triangular_factor(
    M: np.ndarray, G: np.ndarray, P: np.ndarray | None, chunk: int = 4096, pose_first: bool = False
) -> np.ndarray:
    """Upper-triangular R with ``R^T R = A^T A``, by QR over chunks of samples (no N x 6 x 6k array).

    Its singular values are those of A to working precision (unlike ``sqrt(eig(A^T A))``),
    which is what an identifiability test near rank deficiency needs. With
    ``pose_first`` the registration columns come first, so that the trailing block of R is
    the factor of the parameter columns after the registration has been eliminated.
    """
    n = G.shape[0]
    R = None
    for start in range(0, n, chunk):
        sl = slice(start, min(start + chunk, n))
        A = dense_jacobian(M[sl], G[sl], None if P is None else P[sl])
        A = A.reshape(-1, A.shape[2])
        if pose_first and P is not None:
            p = P.shape[2]
            A = np.concatenate([A[:, -p:], A[:, :-p]], axis=1)
        stacked = A if R is None else np.vstack([R, A])
        R = np.linalg.qr(stacked, mode="r")
    return R
