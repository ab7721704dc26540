"""Tests for vfi_drake.core.geometry: pure pair functions of world coordinates."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.autodiffutils import InitializeAutoDiff
from pydrake.math import RotationMatrix
from pydrake.common.eigen_geometry import Quaternion

from vfi_drake.core import geometry as G
from vfi_drake.core import pair_scalar as PS

KINDS = G.PAIR_KINDS
SYMMETRIC = ("point_to_point", "line_to_line", "line_to_line_angle")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _ad_scalar(val):
    return np.asarray(val, dtype=object).reshape(-1)[0]


def random_coords(kind: str, rng: np.random.Generator, k: int = 6) -> tuple[np.ndarray, np.ndarray]:
    da, db = G.PAIR_DIMS[kind]
    xa = rng.normal(size=(k, da))
    xb = rng.normal(size=(k, db))
    if da == 6:
        xa[:, 3:] = _unit(xa[:, 3:])
    xb[:, 3:] = _unit(xb[:, 3:]) if db == 6 else xb[:, 3:]
    return xa, xb


@pytest.mark.parametrize("kind", KINDS)
def test_gradient_matches_autodiff_of_value(kind) -> None:
    rng = np.random.default_rng(1)
    xa, xb = random_coords(kind, rng)
    res = G.PAIR_FUNCTIONS[kind](xa, xb)
    da = xa.shape[1]
    for i in range(xa.shape[0]):
        x_ad = InitializeAutoDiff(np.concatenate((xa[i], xb[i]))).ravel()
        val = G.value(kind, x_ad[:da], x_ad[da:])
        val = _ad_scalar(val)
        assert val.value() == pytest.approx(res.value[i], rel=1e-13, abs=1e-15)
        np.testing.assert_allclose(val.derivatives(), res.gradient[i], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", KINDS)
def test_float_value_matches_generic_value(kind) -> None:
    xa, xb = random_coords(kind, np.random.default_rng(2), k=20)
    np.testing.assert_allclose(G.PAIR_FUNCTIONS[kind](xa, xb).value, G.value(kind, xa, xb), rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("kind", KINDS)
def test_curvature_matches_finite_difference_of_gradient(kind) -> None:
    rng = np.random.default_rng(3)
    xa, xb = random_coords(kind, rng)
    va, vb = rng.normal(size=xa.shape), rng.normal(size=xb.shape)
    res = G.PAIR_FUNCTIONS[kind](xa, xb, va, vb)
    h = 1e-6
    gp = G.PAIR_FUNCTIONS[kind](xa + h * va, xb + h * vb).gradient
    gm = G.PAIR_FUNCTIONS[kind](xa - h * va, xb - h * vb).gradient
    v = np.concatenate((va, vb), axis=1)
    fd = ((gp - gm) / (2 * h) * v).sum(axis=1)
    np.testing.assert_allclose(res.curvature, fd, rtol=1e-6, atol=1e-7)
    # Full Hessian (polarisation) is symmetric and reproduces the quadratic form.
    H = G.hessian(kind, xa, xb)
    np.testing.assert_allclose(H, np.swapaxes(H, 1, 2), atol=1e-12)
    np.testing.assert_allclose(np.einsum("ki,kij,kj->k", v, H, v), res.curvature, rtol=1e-10, atol=1e-12)


def test_line_to_line_angle_hessian_is_2I_blocks() -> None:
    xa, xb = random_coords("line_to_line_angle", np.random.default_rng(4), k=2)
    H = G.hessian("line_to_line_angle", xa, xb)
    E = np.zeros((12, 12))
    E[3:6, 3:6] = E[9:12, 9:12] = 2 * np.eye(3)
    E[3:6, 9:12] = E[9:12, 3:6] = -2 * np.eye(3)
    np.testing.assert_allclose(H, np.broadcast_to(E, H.shape), atol=1e-13)


def test_known_values() -> None:
    # point_to_line: point (0, 2, 0) vs z axis through the origin -> 4
    v = G.point_to_line(np.array([[0.0, 2.0, 5.0]]), np.array([[0, 0, 0, 0, 0, 1.0]])).value
    assert v[0] == pytest.approx(4.0)
    # point_to_plane signed
    v = G.point_to_plane(np.array([[0.0, 0.0, -0.3]]), np.array([[0, 0, 0.2, 0, 0, 1.0]])).value
    assert v[0] == pytest.approx(-0.5)
    # skew lines: x axis at z=0 and y axis at z=1.5 -> 2.25
    v = G.line_to_line(np.array([[0, 0, 0, 1.0, 0, 0]]), np.array([[3, 7, 1.5, 0, 1.0, 0]])).value
    assert v[0] == pytest.approx(2.25)
    # angle: perpendicular -> 2; phi = 0 -> 0; phi = pi -> 4 (eq. 9)
    l = np.array([[0, 0, 0, 1.0, 0, 0]])
    assert G.line_to_line_angle(l, np.array([[0, 0, 0, 0, 1.0, 0]])).value[0] == pytest.approx(2.0)
    assert G.line_to_line_angle(l, l).value[0] == 0.0
    anti = G.line_to_line_angle(l, -l, l * 0.3, l * 0.1)
    assert anti.value[0] == 4.0 and np.all(np.isfinite(anti.gradient)) and np.isfinite(anti.curvature).all()


# ---- hypothesis properties ------------------------------------------------------------------

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(finite, finite, finite).map(np.array)
nonzero3 = vec3.filter(lambda v: np.linalg.norm(v) > 0.1)
quat = st.tuples(finite, finite, finite, finite).filter(lambda q: np.linalg.norm(q) > 0.1)


@st.composite
def coords(draw, kind: str):
    da, db = G.PAIR_DIMS[kind]

    def one(d, need_unit):
        if d == 3:
            return draw(vec3)
        return np.concatenate((draw(vec3), _unit(draw(nonzero3))))

    return one(da, True)[None], one(db, True)[None]


def _transform(x: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    out = x.copy()
    out[:, :3] = x[:, :3] @ R.T + t
    if x.shape[1] == 6:
        out[:, 3:] = x[:, 3:] @ R.T
    return out


@pytest.mark.parametrize("kind", KINDS)
@settings(max_examples=40, deadline=None)
@given(data=st.data(), q=quat, t=vec3)
def test_rigid_transform_invariance(kind, data, q, t) -> None:
    xa, xb = data.draw(coords(kind))
    R = RotationMatrix(Quaternion(np.array(q) / np.linalg.norm(q))).matrix()
    v0 = G.PAIR_FUNCTIONS[kind](xa, xb).value
    v1 = G.PAIR_FUNCTIONS[kind](_transform(xa, R, t), _transform(xb, R, t)).value
    # line_to_line can change branch under rounding only if ‖c‖ sits at the threshold.
    c = np.linalg.norm(np.cross(xa[0, 3:], xb[0, 3:])) if kind == "line_to_line" else 1.0
    if abs(c - G.PARALLEL_EPS) > 1e-9:
        np.testing.assert_allclose(v1, v0, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("kind", SYMMETRIC)
@settings(max_examples=40, deadline=None)
@given(data=st.data())
def test_symmetry(kind, data) -> None:
    xa, xb = data.draw(coords(kind))
    ab = G.PAIR_FUNCTIONS[kind](xa, xb)
    ba = G.PAIR_FUNCTIONS[kind](xb, xa)
    np.testing.assert_allclose(ab.value, ba.value, rtol=1e-12, atol=1e-12)
    da = xa.shape[1]
    np.testing.assert_allclose(ab.gradient[:, :da], ba.gradient[:, da:], rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(oa=vec3, ob=vec3, l=nonzero3, sign=st.sampled_from([1.0, -1.0]), jitter=st.sampled_from([0.0, 1e-16, 1e-13, 1e-9]))
def test_parallel_and_antiparallel_lines(oa, ob, l, sign, jitter) -> None:
    la = _unit(l)
    lb = _unit(sign * la + jitter * np.array([0.3, -0.7, 0.2]))
    xa = np.concatenate((oa, la))[None]
    xb = np.concatenate((ob, lb))[None]
    res = G.line_to_line(xa, xb, np.ones((1, 6)), -np.ones((1, 6)))
    assert np.all(np.isfinite(res.value)) and np.all(np.isfinite(res.gradient)) and np.all(np.isfinite(res.curvature))
    d = ob - oa
    expected = np.dot(np.cross(d, la), np.cross(d, la))
    np.testing.assert_allclose(res.value, expected, rtol=1e-6, atol=1e-9)
    s, t = G.line_to_line_closest_parameters(xa, xb)
    assert np.isfinite(s).all() and np.isfinite(t).all()
    ang = G.line_to_line_angle(xa, xb)
    np.testing.assert_allclose(ang.value, 0.0 if sign > 0 else 4.0, atol=1e-12)


def test_parallel_branch_gradient_matches_autodiff() -> None:
    xa = np.array([[0.1, 0.2, 0.3, 0.0, 0.0, 1.0]])
    for lb in ([0.0, 0.0, 1.0], [0.0, 0.0, -1.0]):
        xb = np.array([[1.0, -0.5, 2.0, *lb]])
        res = G.line_to_line(xa, xb)
        x_ad = InitializeAutoDiff(np.concatenate((xa[0], xb[0]))).ravel()
        val = G.value("line_to_line", x_ad[:6], x_ad[6:])
        np.testing.assert_allclose(_ad_scalar(val).derivatives(), res.gradient[0], atol=1e-12)
        assert res.value[0] == pytest.approx(0.9**2 + 0.7**2)


@settings(max_examples=40, deadline=None)
@given(oa=vec3, ob=vec3, la=nonzero3, lb=nonzero3)
def test_closest_parameters(oa, ob, la, lb) -> None:
    la, lb = _unit(la), _unit(lb)
    if np.linalg.norm(np.cross(la, lb)) < 1e-3:
        return  # ill-conditioned; the parallel case is covered above
    xa, xb = np.concatenate((oa, la))[None], np.concatenate((ob, lb))[None]
    s, t = G.line_to_line_closest_parameters(xa, xb)
    pa, pb = oa + s[0] * la, ob + t[0] * lb
    w = pb - pa
    assert abs(w @ la) < 1e-8 and abs(w @ lb) < 1e-8
    np.testing.assert_allclose(w @ w, G.line_to_line(xa, xb).value[0], rtol=1e-7, atol=1e-9)


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match="xa"):
        G.point_to_point(np.zeros((2, 6)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="xb"):
        G.point_to_line(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="xa_dot"):
        G.point_to_point(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros((1, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="kind"):
        G.value("sphere_to_sphere", np.zeros(3), np.zeros(3))


@pytest.mark.parametrize("kind", KINDS)
def test_plain_float_kernels_match_the_vectorised_ones(kind) -> None:
    """core/pair_scalar (small groups in DistanceBatch) gives the vectorised kernels' numbers to
    rounding, with and without velocities, the parallel branch of line–line included."""
    from vfi_drake.core.pair_scalar import scalar_group

    rng = np.random.default_rng(7)
    for trial in range(40):
        k = int(rng.integers(1, 5))
        X = rng.normal(size=(k, 12))
        Xd = rng.normal(size=(k, 12))
        if kind == "line_to_line" and trial % 2:
            X[:, 9:12] = X[:, 3:6] * (1.0 + 1e-9 * rng.normal()) * rng.choice([-1.0, 1.0])
        for xd in (Xd, None):
            ref = G.PAIR_KERNELS[kind](X, xd)
            got = scalar_group(kind, X, xd)
            for r, g in zip(ref, got):
                if r is None:
                    assert g is None
                    continue
                np.testing.assert_allclose(g, r, rtol=1e-12, atol=1e-12 * (1.0 + np.abs(r).max()))


@pytest.mark.parametrize("kind", sorted(G.CURVATURE_KERNELS))
def test_curvature_only_kernels_give_the_kernels_curvature_bit_for_bit(kind) -> None:
    rng = np.random.default_rng(11)
    X, Xd = rng.normal(size=(7, 12)), rng.normal(size=(7, 12))
    np.testing.assert_array_equal(G.CURVATURE_KERNELS[kind](X, Xd), G.PAIR_KERNELS[kind](X, Xd)[2])


def test_quadratic_kernel_is_the_kinds_own_kernels_bit_for_bit() -> None:
    """PS.quadratic_kernel (one kernel for rows of several quadratic kinds, as DistanceBatch uses
    it) gives each row what its kind's kernel gives it, exactly (value, gradient, curvature)."""
    rng = np.random.default_rng(4)
    kinds = [PS.QUADRATIC_KINDS[i] for i in rng.integers(0, 3, 40)]
    kernel, curvature = PS.quadratic_kernel(kinds)
    for scale in (1e-8, 1.0, 1e6):
        X, Xd = rng.normal(size=(40, 12)) * scale, rng.normal(size=(40, 12))
        value, grad, curv = kernel(X, Xd)
        np.testing.assert_array_equal(curvature(X, Xd), curv)
        assert kernel(X, None)[2] is None
        for i, kind in enumerate(kinds):
            v, g, c = G.PAIR_KERNELS[kind](X[i:i + 1], Xd[i:i + 1])
            assert value[i] == v[0] and c[0] == curv[i]
            np.testing.assert_array_equal(grad[i], g[0])
    with pytest.raises(ValueError, match="point_to_line"):
        PS.quadratic_kernel(["point_to_line"])
