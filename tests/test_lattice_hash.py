"""The anchor lattice's block hash spreads every coordinate of a block key (issue 18)."""

import numpy as np

from hfrecon.mapping import _kernels as K
from hfrecon.mapping.anchors import AnchorStore


def _longest_run(occupied: np.ndarray) -> int:
    best = run = 0
    for o in np.concatenate([occupied, occupied]):  # the table wraps around
        run = run + 1 if o else 0
        best = max(best, run)
    return min(best, len(occupied))


def test_blocks_along_each_axis_do_not_cluster_in_the_table():
    for axis in range(3):
        store = AnchorStore(0.1)
        cells = np.zeros((96, 3), np.int64)
        cells[:, axis] = 8 * np.arange(96) - 400  # one cell in each of 96 blocks on a line
        store.insert_cells(cells)
        assert store.n_blocks == 96 and store.size == 96
        occupied = store.keys != K.EMPTY
        # a multiplicative hash masked to its low bits ignored x: one run of 96 slots
        assert _longest_run(occupied) <= 12, axis
        # and every anchor is found again: the features of the anchor centres hold themselves
        idx, val = store.features(store.centres(), np.eye(3) * 100.0, 27, 0)
        assert np.all((idx == np.arange(96)[:, None]).any(axis=1))
