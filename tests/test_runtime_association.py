"""Track association (:func:`vlink.runtime.tracking.associate`): scipy's optimal assignment
gives the greedy nearest-neighbour pairs wherever those are unambiguous, and more pairs
where greedy takes one ball's track for another."""

from __future__ import annotations

import numpy as np
import pytest

from vlink.errors import InputError
from vlink.runtime.tracking import associate


def greedy(dist: np.ndarray, gates: np.ndarray) -> list[tuple[int, int]]:
    """The greedy nearest-neighbour association that :func:`associate` replaces."""
    pairs = sorted((float(dist[i, j]), i, j) for i in range(dist.shape[0])
                   for j in range(dist.shape[1]))  # fmt: skip
    used_c: set[int] = set()
    used_t: set[int] = set()
    out = []
    for d, i, j in pairs:
        if i in used_c or j in used_t or d > gates[i, j]:
            continue
        used_c.add(i)
        used_t.add(j)
        out.append((i, j))
    return sorted(out)


def _scene(rng: np.random.Generator, n_tracks: int, n_cands: int, noise: float):
    """Balls on a 0.3 m grid (well apart for a 0.1 m gate), candidates near some of them,
    and clutter far from every track."""
    cells = rng.permutation(np.stack(np.meshgrid(range(5), range(5)), -1).reshape(-1, 2))
    tracks = np.c_[cells[:n_tracks] * 0.3, np.zeros(n_tracks)]
    seen = rng.permutation(n_tracks)[: min(n_cands, n_tracks)]
    cands = tracks[seen] + rng.normal(0, noise, (len(seen), 3))
    clutter = np.c_[cells[n_tracks : n_tracks + 2] * 0.3, np.zeros(2)] + 0.15
    cands = np.concatenate([cands, clutter[: max(0, n_cands - len(seen))]])
    dist = np.linalg.norm(cands[:, None] - tracks[None], axis=-1)
    return dist, np.full(dist.shape, 0.1)


@pytest.mark.parametrize("seed", range(40))
def test_the_assignment_equals_greedy_where_every_ball_is_well_apart(seed):
    rng = np.random.default_rng(seed)
    dist, gates = _scene(rng, int(rng.integers(0, 7)), int(rng.integers(0, 8)), 0.02)
    assert associate(dist, gates) == greedy(dist, gates)


def test_where_greedy_takes_the_nearer_ball_the_assignment_keeps_both_tracks():
    # 1-D: tracks at 0 and 0.07 m, candidates at 0.02 and -0.06 m, gate 0.1 m
    tracks, cands = np.array([0.0, 0.07]), np.array([0.02, -0.06])
    dist = np.abs(cands[:, None] - tracks[None])
    gates = np.full(dist.shape, 0.1)
    assert greedy(dist, gates) == [(0, 0)]  # candidate 1 would start a second track
    assert associate(dist, gates) == [(0, 1), (1, 0)]


def test_nothing_within_a_gate_and_empty_inputs_give_no_pairs():
    assert associate(np.full((2, 3), 0.5), np.full((2, 3), 0.1)) == []
    assert associate(np.zeros((0, 2)), np.zeros((0, 2))) == []
    assert associate(np.zeros((2, 0)), np.zeros((2, 0))) == []
    with pytest.raises(InputError, match="one"):
        associate(np.zeros((2, 2)), np.zeros((2, 3)))
