"""Street trees: a trunk clear of the actors, a canopy that may overhang them."""

import numpy as np

from labelformer_core.sim.raycast import KIND_POROUS, KIND_SOLID
from labelformer_core.sim.world import (
    TREE_CANOPY_BOTTOM_M,
    TREE_CANOPY_CLEARANCE_M,
    TREE_TRUNK_RADIUS_M,
    tree_parts,
)


def test_a_tree_with_nothing_near_has_a_trunk_up_to_its_canopy():
    rows = tree_parts(
        np.random.default_rng(0), np.array([3.0, 4.0]), 0.0, np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    )
    (trunk, k0, p0), (canopy, k1, _) = rows
    assert (k0, p0, k1) == (KIND_SOLID, 1.0, KIND_POROUS)
    np.testing.assert_allclose(trunk[:2], [3.0, 4.0])
    np.testing.assert_allclose(canopy[:2], [3.0, 4.0])
    assert TREE_CANOPY_BOTTOM_M[0] <= canopy[2] <= TREE_CANOPY_BOTTOM_M[1]
    assert trunk[2] + trunk[5] > canopy[2]  # the trunk reaches into the canopy


def test_the_canopy_clears_the_bus_under_it_and_the_trunk_stands_clear_of_it():
    bus = np.array([[0.0, 0.0]]), np.array([2.5]), np.array([4.4])  # a disc 2.5 m wide, 4.4 m tall
    rows = tree_parts(np.random.default_rng(1), np.array([3.2, 0.0]), 0.0, *bus)  # 3.2 > 0.5 + 2.5
    canopy = rows[1][0]
    assert canopy[2] == 4.4 + TREE_CANOPY_CLEARANCE_M  # raised above the bus (drawn at most 4.5 m)
    # a car under it: the drawn height stands
    car = np.array([[0.0, 0.0]]), np.array([2.5]), np.array([1.5])
    canopy = tree_parts(np.random.default_rng(1), np.array([3.2, 0.0]), 0.0, *car)[1][0]
    assert TREE_CANOPY_BOTTOM_M[0] <= canopy[2] <= TREE_CANOPY_BOTTOM_M[1]
    # the trunk itself inside a keep-out: no tree
    assert (
        tree_parts(np.random.default_rng(1), np.array([2.5 + TREE_TRUNK_RADIUS_M - 0.1, 0.0]), 0.0, *car)
        == []
    )
    # the ego's carriageway (no top) under the canopy: no tree
    road = np.array([[0.0, 0.0]]), np.array([4.0]), np.array([np.inf])
    assert tree_parts(np.random.default_rng(1), np.array([4.6, 0.0]), 0.0, *road) == []
