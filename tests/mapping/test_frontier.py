"""Frontier rules on hand-built label grids (closed-form answers) and on random grids (properties)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapping import InvalidInputError, Label, frontier_mask
from mapping.frontier import dilate6

U, F, O = int(Label.UNKNOWN), int(Label.FREE), int(Label.OCCUPIED)


def grid(n: int = 5) -> np.ndarray:
    return np.full((n, n, n), U, dtype=np.uint8)


def test_boundary_rule_marks_the_six_neighbours_of_a_lone_observed_voxel() -> None:
    for label in (F, O):
        g = grid()
        g[2, 2, 2] = label
        got = set(map(tuple, np.argwhere(frontier_mask(g, "boundary"))))
        assert got == {(1, 2, 2), (3, 2, 2), (2, 1, 2), (2, 3, 2), (2, 2, 1), (2, 2, 3)}
        assert not frontier_mask(g, "free_occupied").any()


def test_free_occupied_rule_needs_both_labels_next_to_the_unknown_voxel() -> None:
    g = grid()
    g[2, 2, 3] = F
    g[2, 3, 2] = O
    # (2, 3, 3) and (2, 2, 2) each touch the free and the occupied voxel; nothing else does.
    got = set(map(tuple, np.argwhere(frontier_mask(g, "free_occupied"))))
    assert got == {(2, 3, 3), (2, 2, 2)}
    assert frontier_mask(g, "boundary").sum() == 10


def test_grid_border_and_fully_observed_grids_have_no_frontier() -> None:
    assert not frontier_mask(grid(), "boundary").any()
    full = np.full((4, 4, 4), F, dtype=np.uint8)
    full[1:3, 1:3, 1:3] = O
    assert not frontier_mask(full, "boundary").any()
    assert not frontier_mask(full, "free_occupied").any()


def test_unknown_rule_and_bad_grids_raise() -> None:
    with pytest.raises(InvalidInputError, match="frontier rule"):
        frontier_mask(grid(), "nearest")
    with pytest.raises(InvalidInputError, match="3-D"):
        frontier_mask(np.zeros((4, 4), dtype=np.uint8))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shape=st.tuples(*[st.integers(1, 7)] * 3))
def test_rules_match_a_brute_force_neighbour_count(seed: int, shape: tuple[int, int, int]) -> None:
    g = np.random.default_rng(seed).integers(0, 3, size=shape).astype(np.uint8)
    boundary = frontier_mask(g, "boundary")
    free_occ = frontier_mask(g, "free_occupied")
    for idx in np.ndindex(*shape):
        labels = []
        for axis in range(3):
            for step in (-1, 1):
                nb = list(idx)
                nb[axis] += step
                if 0 <= nb[axis] < shape[axis]:
                    labels.append(g[tuple(nb)])
        unknown = g[idx] == U
        assert boundary[idx] == (unknown and any(lab != U for lab in labels))
        assert free_occ[idx] == (unknown and F in labels and O in labels)
    assert np.all(free_occ <= boundary)
    assert np.array_equal(dilate6(np.zeros(shape, dtype=bool)), np.zeros(shape, dtype=bool))
