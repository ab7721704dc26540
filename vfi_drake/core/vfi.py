"""Vector field inequalities as plain functions of numpy arrays (paper Sec. III, eqs. 5–7).

Given a distance ``D`` (squared or signed, as the pair defines), its velocity Jacobian ``J_D``
(``Ḋ = J_D v + ζ``), its drift ``bias`` (``D̈ = J_D v̇ + bias``) and a safe value ``D_safe``,
these functions return linear rows ``A u ≤ b`` in the control input ``u`` (``q̇`` for first
order, ``q̈`` for second order):

============  ===========================================  =============================================
order / side  keep out (``D ≥ D_safe``)                    keep in (``D ≤ D_safe``)
============  ===========================================  =============================================
1 (eq. 5/7)   ``−J u ≤ η D̃ + ζ``                           ``J u ≤ −η D̃ − ζ``
2 (eq. 6/7)   ``−J u ≤ η₁ Ḋ + η₂ D̃ + bias + ζ̇``            ``J u ≤ −(η₁ Ḋ + η₂ D̃ + bias + ζ̇)``
============  ===========================================  =============================================

with ``D̃ = D − D_safe``. ``ζ`` is the part of the distance rate caused by the motion of
obstacles not driven by ``u`` (Marinho et al.'s residual), ``ζ̇`` its acceleration counterpart.
For a static obstacle the second-order right-hand side is the paper's
``β_d = (η₁ J_d + J̇_d) q̇ + η₂ d̃``.

Braking bound (second order, an extension of the paper, ``VfiGains.braking``): a second-order
row whose distance closes faster than the fast mode of ``D̃̈ + η₁ D̃̇ + η₂ D̃ = 0`` allows
(``D̃̇ < r_f D̃``, ``r_f = −(η₁ + √(η₁² − 4η₂))/2``) would, even when met with equality,
overshoot the boundary: Lemma 1's premise ``η₁ D̃ ≥ 2|D̃̇|`` excludes such states, but a moving
obstacle, a fallback step or a start outside the premise produces them. There the row also
asks for the constant deceleration that stops exactly at the boundary, ``D̃̈ ≥ D̃̇²/(2D̃)``
(in the safe direction: keep-in rows mirrored). Inside ``{D̃̇ ≥ r_f D̃}`` — which contains Lemma 1's
premise — the rows are the paper's; on its edge the braking bound is half the VFI's
(``r_f² D̃/2`` vs ``r_f² D̃``), so the right-hand side is continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vfi_drake.core.config import require, require_nonnegative, require_positive
from vfi_drake.core.rhs_kernel import first_order_rhs, second_order_rhs

Side = Literal["keep_out", "keep_in"]


@dataclass
class VfiGains:
    """Gains of the first-order (``eta``, eq. 5) and second-order (``eta1``, ``eta2``, eq. 6) VFIs.

    The second-order gains must satisfy ``eta1² − 4·eta2 > 0`` (a non-oscillatory, in the worst
    case exponential, approach; required by Lemma 1). ``braking`` adds the second-order braking
    bound of the module docstring (``false``: the paper's rows exactly).
    """

    eta: float = 0.36
    eta1: float = 1.5
    eta2: float = 0.3
    braking: bool = True

    def __post_init__(self) -> None:
        require_nonnegative("eta", self.eta)
        require_positive("eta1", self.eta1)
        require_positive("eta2", self.eta2)
        disc = self.eta1**2 - 4.0 * self.eta2
        require(disc > 0, "eta1", self.eta1, f"eta1² − 4·eta2 = {disc:.6g} must be > 0 (eta2 = {self.eta2})")

    @property
    def fast_root(self) -> float:
        """The fast (most negative) root ``r_f`` of ``s² + η₁ s + η₂`` (eq. 6's closed loop)."""
        return -0.5 * (self.eta1 + math.sqrt(self.eta1**2 - 4.0 * self.eta2))  # np.sqrt's value, no dispatch


def vfi_rhs(
    order: int,
    keep_in: np.ndarray,
    D_tilde: np.ndarray,
    gains: VfiGains,
    *,
    rate: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    zeta: np.ndarray | float = 0.0,
    zeta_dot: np.ndarray | float = 0.0,
    dt: float = 0.0,
) -> np.ndarray:
    """Right-hand sides ``b`` of the rows ``A u ≤ b`` with ``A = ±J`` (+ keep in, − keep out).

    The one place where eqs. (5)–(7) are written in numpy; every constraint uses it (the compiled
    loops of ``core/rhs_kernel.py`` and ``constraints/row_kernels.py`` repeat its arithmetic
    operation for operation, checked bit for bit by ``tests/test_vfi.py`` and
    ``tests/test_fused_spec_rows.py``).

    ``dt > 0`` (first order only) corrects the continuous-time bound for a control period: the
    velocity command is held for ``dt``, so over a step ``D`` changes by
    ``dt·J u + ½dt²·uᵀ∇²D u + …``, and the curvature term — invisible to eq. (5) — makes the
    distance overshoot when the motion is tangent to the boundary (e.g. sliding along the cup's
    cone). With ``bias = q̇ᵀ∇²D q̇`` at the current (last commanded) velocity, requiring
    ``D̃ₖ₊₁ ≥ (1 − η dt) D̃ₖ`` gives ``−J u ≤ η D̃ + ½dt·bias`` (keep out) and
    ``J u ≤ −η D̃ − ½dt·bias`` (keep in); the correction is applied only where it tightens.
    (The velocity controller then re-checks the curvature at the new command, see
    ``ControllerConfig.discrete_correction``.)
    """
    # A float zeta (or zeta_dot) of 0.0 is not added: x + 0.0 is x (up to the sign of a zero).
    no_zeta = isinstance(zeta, float) and zeta == 0.0
    if _compiled_case(keep_in, D_tilde) and no_zeta:
        # The compiled loop (rhs_kernel): the same operations, for 1-D float rows.
        if order == 1:
            with_bias = dt > 0.0 and bias is not None
            if not with_bias or _float_rows(bias, D_tilde):
                return first_order_rhs(keep_in, D_tilde, gains.eta, bias if with_bias else D_tilde, 0.5 * dt, with_bias)
        elif order == 2 and isinstance(zeta_dot, float) and zeta_dot == 0.0 and _float_rows(rate, D_tilde) \
                and _float_rows(bias, D_tilde):
            out, braking = second_order_rhs(keep_in, D_tilde, rate, bias, gains.eta1, gains.eta2,
                                            gains.fast_root if gains.braking else 0.0, gains.braking)
            if not braking:
                return out
    if order == 1:
        rhs = gains.eta * D_tilde if no_zeta else gains.eta * D_tilde + zeta
        if dt > 0.0 and bias is not None:
            c = 0.5 * dt * np.asarray(bias)
            rhs = rhs + np.where(keep_in, np.maximum(c, 0.0), np.minimum(c, 0.0))
    elif order == 2:
        if rate is None or bias is None:
            raise ValueError("second-order VFI rows need both `rate` and `bias`")
        drift = bias if isinstance(zeta_dot, float) and zeta_dot == 0.0 else bias + zeta_dot
        rhs = gains.eta1 * rate + gains.eta2 * D_tilde + drift
        if gains.braking:
            rhs = _braking(keep_in, D_tilde, rate, drift, rhs, gains.fast_root)
    else:
        raise ValueError(f"order = {order!r}: must be 1 or 2")
    return np.where(keep_in, -rhs, rhs)


def _float_rows(x, like: np.ndarray) -> bool:
    return isinstance(x, np.ndarray) and x.dtype == np.float64 and x.shape == like.shape and x.flags.c_contiguous


def _compiled_case(keep_in, D_tilde) -> bool:
    """Rows the compiled loops take: 1-D contiguous float ``D̃`` and bool ``keep_in`` alike."""
    return (isinstance(D_tilde, np.ndarray) and D_tilde.ndim == 1 and D_tilde.dtype == np.float64
            and D_tilde.flags.c_contiguous and isinstance(keep_in, np.ndarray) and keep_in.dtype == np.bool_
            and keep_in.shape == D_tilde.shape and keep_in.flags.c_contiguous)


def _braking(keep_in, D_tilde, rate, drift, rhs, fast_root):
    """``rhs`` lowered to the braking bound where it applies (module docstring).

    ``drift = bias + ζ̇``, so ``D̈ = J u + drift``. Keep out, ``−J u ≤ rhs`` means
    ``D̈ ≥ drift − rhs``: the bound ``D̈ ≥ Ḋ²/(2D̃)`` is ``rhs ≤ drift − Ḋ²/(2D̃)``. Keep in,
    ``J u ≤ −rhs`` means ``−D̈ ≥ rhs − drift``: the bound is ``rhs ≥ drift + Ḋ²/(2|D̃|)``. With
    ``σ = +1`` (keep out) / ``−1`` (keep in) both read ``σ rhs ≤ σ drift − need``.
    """
    sigma = np.where(keep_in, -1.0, 1.0)
    gap = sigma * D_tilde  # > 0: inside the safe set
    closing = sigma * rate  # < 0: towards the boundary
    fast = (gap > 0.0) & (closing < fast_root * gap)
    if not fast.any():  # the common case: ~3 µs for the check
        return rhs
    with np.errstate(divide="ignore", invalid="ignore"):
        need = np.where(fast, closing**2 / (2.0 * np.where(fast, gap, 1.0)), 0.0)
    # Safe-direction rhs: σ·rhs ≤ σ·drift − need where braking applies.
    limited = sigma * np.minimum(sigma * rhs, sigma * drift - need)
    return np.where(fast, limited, rhs)


def vfi_rows(
    order: int,
    side: Side | np.ndarray,
    D: np.ndarray,
    D_safe: np.ndarray,
    J: np.ndarray,
    gains: VfiGains,
    *,
    rate: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    zeta: np.ndarray | float = 0.0,
    zeta_dot: np.ndarray | float = 0.0,
    dt: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Rows ``(A, b)`` of ``A u ≤ b`` for k distances (eqs. 5–7; table in the module docstring).

    Args:
        order: 1 (u = q̇) or 2 (u = q̈).
        side: ``"keep_out"``, ``"keep_in"``, or a boolean array (True = keep in) per row.
        D, D_safe: (k,) distances and safe distances, in the pair's units (squared metres for
            squared distances, metres for signed point–plane distances).
        J: (k, n) Jacobians of D w.r.t. the decision variables.
        rate: (k,) total distance rate ``Ḋ`` (second order only).
        bias: (k,) drift ``J̇ v`` (second order; first order with ``dt``, see :func:`vfi_rhs`).
        zeta, zeta_dot: obstacle-motion contributions to ``Ḋ`` and ``D̈``.
        dt: control period for the first-order discrete-time correction (0 = none).
    """
    D = np.asarray(D, dtype=float)
    D_tilde = D - np.asarray(D_safe, dtype=float)
    if isinstance(side, str):
        keep_in = np.full(D.shape, side == "keep_in")
    else:
        keep_in = np.asarray(side, dtype=bool)
    sign = np.where(keep_in, 1.0, -1.0)  # A = sign·J
    rate = None if rate is None else np.asarray(rate, dtype=float)
    bias = None if bias is None else np.asarray(bias, dtype=float)
    b = vfi_rhs(order, keep_in, D_tilde, gains, rate=rate, bias=bias, zeta=zeta, zeta_dot=zeta_dot, dt=dt)
    return sign[:, None] * np.asarray(J, dtype=float), b


def lemma1_condition(D: np.ndarray, D_safe: np.ndarray, rate: np.ndarray, eta1: float, keep_in: np.ndarray | bool = False) -> np.ndarray:
    """Per row, whether Lemma 1's premise ``eta1 ≥ 2|Ḋ₀|/D̃₀`` with ``D̃₀ > 0`` holds.

    For keep-in rows the distance error is measured the other way (``D̃ = D_safe − D``).
    """
    D_tilde = np.where(keep_in, np.asarray(D_safe) - D, D - np.asarray(D_safe))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (D_tilde > 0) & (eta1 * D_tilde >= 2.0 * np.abs(rate))


__all__ = ["VfiGains", "vfi_rows", "vfi_rhs", "lemma1_condition", "Side"]
