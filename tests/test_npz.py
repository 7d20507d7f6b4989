"""hfrecon.npz.read_npz, the one .npz reader (truth file, run grids, Hilbert map state): a
missing, truncated or foreign file is a one-line InputError naming the file's kind."""

import numpy as np
import pytest

from hfrecon.errors import InputError
from hfrecon.mapping.hilbert import HilbertMap
from hfrecon.npz import read_npz
from hfrecon.truth import Truth


def _truncated(tmp_path):
    good = tmp_path / "good.npz"
    np.savez(good, a=np.arange(1000.0), b=np.ones(50))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(good.read_bytes()[:-40])  # the zip's central directory is cut off
    return bad


def test_reads_every_array_in_order(tmp_path):
    path = tmp_path / "x.npz"
    np.savez(path, b=np.ones(2), a=np.zeros(3))
    data = read_npz(path, "test")
    assert list(data) == ["b", "a"] and data["a"].shape == (3,)


@pytest.mark.parametrize(
    ("load", "what"),
    [(Truth.load, "truth"), (HilbertMap.load, "Hilbert map state"), (None, "grid")],
)
def test_missing_and_truncated_files_are_one_line(tmp_path, load, what):
    read = load or (lambda p: read_npz(p, what))
    with pytest.raises(InputError, match=f"no such {what} file"):
        read(tmp_path / "nope.npz")
    with pytest.raises(InputError, match=f"not a readable {what} .npz"):
        read(_truncated(tmp_path))
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, o=np.array([{"a": 1}], dtype=object))
    with pytest.raises(InputError, match=f"not a readable {what} .npz"):
        read(pickled)  # no pickle, ever
