"""Tests for vfi_drake.core.primitives: construction, normalisation and validation."""

from __future__ import annotations

import numpy as np
import pytest
from chains import chain_link_frame, make_chain_plant

from vfi_drake.core.primitives import Line, Plane, Point


@pytest.fixture(scope="module")
def plant():
    return make_chain_plant()


def test_defaults_and_normalisation(plant) -> None:
    W = plant.world_frame()
    pt = Point(W)
    np.testing.assert_array_equal(pt.p_F, np.zeros(3))
    line = Line(chain_link_frame(plant, 2), [0.0, 3.0, 4.0], p_F=[1, 2, 3])
    np.testing.assert_allclose(line.direction_F, [0.0, 0.6, 0.8], rtol=0, atol=1e-16)
    assert line.p_F.dtype == float
    plane = Plane(W, (0, 0, -2))
    np.testing.assert_array_equal(plane.normal_F, [0, 0, -1])


def test_arrays_are_read_only_and_copied(plant) -> None:
    src = np.array([1.0, 0.0, 0.0])
    line = Line(plant.world_frame(), src)
    src[0] = 5.0
    assert line.direction_F[0] == 1.0
    with pytest.raises(ValueError):
        line.direction_F[0] = 2.0
    with pytest.raises(Exception):
        line.p_F = np.ones(3)  # frozen dataclass


@pytest.mark.parametrize(
    "make, arg",
    [
        (lambda W: Line(W, [0, 0, 0]), "direction_F"),
        (lambda W: Line(W, [1e-13, 0, 0]), "direction_F"),
        (lambda W: Plane(W, [0, 0, 0]), "normal_F"),
        (lambda W: Point(W, [np.nan, 0, 0]), "p_F"),
        (lambda W: Point(W, [np.inf, 0, 0]), "p_F"),
        (lambda W: Line(W, [1, 0, np.nan]), "direction_F"),
        (lambda W: Plane(W, [0, 0, 1], p_F=[0, np.nan, 0]), "p_F"),
        (lambda W: Point(W, [1, 2]), "p_F"),
        (lambda W: Line(W, [[1, 0, 0]]), "direction_F"),
        (lambda W: Point(W, "abc"), "p_F"),
    ],
)
def test_degenerate_inputs_raise_value_error_naming_argument(plant, make, arg) -> None:
    with pytest.raises(ValueError, match=arg):
        make(plant.world_frame())


def test_frame_must_be_a_frame() -> None:
    with pytest.raises(TypeError, match="frame"):
        Point("world")
