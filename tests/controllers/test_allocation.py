"""Pseudo-inverse allocation and its feasible region (eq. 12-15, 21-23) against hand results and theory."""

from functools import cache

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from doa.controllers.allocation import build_allocator, pseudo_inverse
from doa.core.errors import FaultError, PlantError
from doa.plant.model import Fault, load_plant

B3 = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 1.0]])
BOX3 = Fault("box", -np.ones(3), np.ones(3))


def test_FB_is_identity(mimo):
    for W in (np.eye(5), np.diag([1.0, 2.0, 3.0, 4.0, 5.0])):
        F = pseudo_inverse(mimo.B, W)
        np.testing.assert_allclose(mimo.B @ F, np.eye(2), atol=1e-13)


def test_hand_checked_hexagon():
    """B = [[1,0,1],[0,1,1]], box [-1,1]^3: F = [[2,-1],[-1,2],[1,1]]/3, region hexagon of area 9."""
    alloc = build_allocator(B3, BOX3)
    np.testing.assert_allclose(alloc.F, np.array([[2, -1], [-1, 2], [1, 1]]) / 3, atol=1e-15)
    verts = alloc.region().vertices()
    expected = {(2, 1), (1, 2), (-1, 1), (-2, -1), (-1, -2), (1, -1)}
    assert {tuple(np.round(v, 12)) for v in verts} == expected
    assert alloc.region().volume() == pytest.approx(9.0)
    # attainable zonotope: hexagon (2,2),(0,2),(-2,0),(-2,-2),(0,-2),(2,0), area 12
    att = alloc.attainable_vertices()
    assert {tuple(np.round(v, 12)) for v in att} == {(2, 2), (0, 2), (-2, 0), (-2, -2), (0, -2), (2, 0)}
    assert alloc.volume_ratio() == pytest.approx(0.75)


@pytest.mark.parametrize("fault", ["none", "tighter", "stuck"])
def test_region_inside_attainable_set(mimo, fault):
    alloc = build_allocator(mimo.B, mimo.fault(fault))
    hull = Delaunay(alloc.attainable_vertices())
    assert np.all(hull.find_simplex(alloc.region().vertices(), tol=1e-9) >= 0)
    assert 0 < alloc.volume_ratio() < 1


@cache
def _allocator(fault):
    """One plant, allocator and region per fault for all examples (building them is not under test)."""
    mimo = load_plant("mimo2x5")
    f = mimo.fault(fault)
    alloc = build_allocator(mimo.B, f)
    return mimo, f, alloc, alloc.region().vertices()


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["none", "tighter", "stuck"]),
       st.lists(st.floats(0, 1), min_size=16, max_size=16))
def test_allocation_inside_region_is_exact_and_admissible(fault, weights):
    """A convex combination of region vertices is allocated with B u = v exactly and u in the box."""
    mimo, f, alloc, V = _allocator(fault)
    w = np.array(weights[: len(V)]) + 1e-9
    v = (w / w.sum()) @ V
    u = alloc.allocate(v)
    np.testing.assert_allclose(mimo.B @ u, v, atol=1e-12)
    lo, hi = f.lo.copy(), f.hi.copy()
    for i, p in f.stuck:
        lo[i] = hi[i] = p
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)


def test_stuck_actuator_shifts_region_by_eq23(mimo):
    f = mimo.fault("stuck")
    alloc = build_allocator(mimo.B, f)
    v_st = mimo.B[:, 1] * 0.5
    np.testing.assert_allclose(alloc.v_st, v_st)
    Bsa = np.delete(mimo.B, 1, axis=1)
    Fsa = pseudo_inverse(Bsa)
    # eq. 23: lo_sa + F v_st <= F v <= hi_sa + F v_st
    region = alloc.region()
    np.testing.assert_allclose(region.G[:4], Fsa)
    np.testing.assert_allclose(region.g[:4], 1 + Fsa @ v_st)
    np.testing.assert_allclose(region.g[4:], 1 - Fsa @ v_st)


def test_several_stuck_actuators_while_rank_allows(mimo):
    f = mimo.fault("none").with_stuck(0, 0.05).with_stuck(2, -0.02).with_stuck(4, 0.0)
    alloc = build_allocator(mimo.B, f)
    np.testing.assert_allclose(mimo.B @ alloc.allocate(np.zeros(2)), 0, atol=1e-14)
    assert alloc.allocate(np.zeros(2))[[0, 2, 4]].tolist() == [0.05, -0.02, 0.0]


def test_rank_loss_is_an_error():
    B = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(FaultError, match="cannot span the 2-D virtual-control space"):
        build_allocator(B, Fault("f", -np.ones(3), np.ones(3), stuck=((2, 0.0),)))


def test_origin_not_admissible_is_an_error():
    B = np.array([[1.0, 1.0, 1.0]])
    f = Fault("hard", -np.ones(3) * 0.1, np.ones(3) * 0.1, stuck=((2, 1.0),))
    with pytest.raises(FaultError, match="origin is not admissible"):
        build_allocator(B, f)


def test_plant_file_fault_leaving_too_few_actuators(tmp_path, scalar_plant_file):
    text = scalar_plant_file().read_text().replace(
        "stuck = [{ actuator = 3, position = 0.5 }]",
        "stuck = [{ actuator = 1, position = 0.0 }, { actuator = 2, position = 0.0 }, "
        "{ actuator = 3, position = 0.0 }]")
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(PlantError, match="at least 1 independent healthy actuators"):
        load_plant(p)


def test_stuck_index_out_of_range(tmp_path, scalar_plant_file):
    text = scalar_plant_file().read_text().replace("actuator = 3", "actuator = 7")
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(PlantError, match=r"stuck.actuator': got 7, expected an actuator index in 1..3"):
        load_plant(p)
