"""The final result's grids deflated before it comes (issue 18, thirteenth pass):
`GridFileSink.prepare` and `atomic.npz_bytes(deflated=...)` write the same bytes, only for
the very arrays that were prepared, and a threaded run hands the final fusion's grids on."""

from __future__ import annotations

import threading

import numpy as np
from pipeline_fakes import FakeHilbert, FakePrior, side_pass
from tiny_scene import TINY_SCENE

from hfrecon import atomic
from hfrecon.config import load_config
from hfrecon.io.sinks import CompositeSink, GridFileSink
from hfrecon.pipeline import ReconPipeline

CFG = [
    *TINY_SCENE,
    "output.every=2",
]


def test_npz_bytes_with_members_deflated_before_are_the_same_bytes():
    rng = np.random.default_rng(0)
    arrays = {
        "a": rng.random((20, 30, 7)).astype(np.float32),
        "b": np.full((40, 40), 0.5, np.float32),
        "c": np.arange(3.0),
    }
    whole = atomic.npz_bytes(arrays)
    for some in ({"a"}, {"a", "c"}, set(arrays)):
        deflated = {n: atomic.npy_deflated(arrays[n]) for n in some}
        assert atomic.npz_bytes(arrays, deflated=deflated) == whole
    assert atomic.npz_bytes(arrays, deflated={"zz": b"unused"}) == whole


def _final():
    pipe = ReconPipeline.from_config(
        load_config(overrides=CFG), hilbert=FakeHilbert(), prior=FakePrior()
    )
    for f in side_pass(5):
        pipe.step(f)
    return pipe, pipe.finish()


def test_prepared_grids_are_written_as_their_streams_only_when_the_same_arrays(
    tmp_path, monkeypatch
):
    pipe, final = _final()
    assert final.grids is not None
    plain = GridFileSink(tmp_path / "p.npz", tmp_path / "p.ply", pipe.workspace, mesher=pipe.mesher)
    plain.finish(final)
    deflated = []
    real = atomic.npz_bytes

    def recorded(arrays, compresslevel=1, **kw):
        deflated.append(sorted(kw.get("deflated") or {}))
        return real(arrays, compresslevel, **kw)

    from hfrecon.io import sinks

    monkeypatch.setattr(sinks, "npz_bytes", recorded)
    early = GridFileSink(tmp_path / "e.npz", tmp_path / "e.ply", pipe.workspace, mesher=pipe.mesher)
    stale = dict(final.grids, counts=np.array(final.grids["counts"]))  # an equal copy: not used
    early.prepare({k: v for k, v in stale.items() if k != "fused"})
    early.finish(final)
    assert (tmp_path / "e.npz").read_bytes() == (tmp_path / "p.npz").read_bytes()
    assert deflated == [sorted(k for k in final.grids if k not in ("fused", "counts"))]
    assert early._early_thread is None  # waited for


def test_a_threaded_run_hands_the_final_fusions_grids_to_prepare():
    cfg = load_config(overrides=[*CFG, "output.threads=true"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    got = []

    class Files:
        def __init__(self):
            self.final = None

        def write(self, result):
            pass

        def prepare(self, grids):
            got.append((dict(grids), threading.get_ident()))

        def finish(self, final):
            self.final = final

        def abort(self):
            pass

    files = Files()
    pipe.run(side_pass(5), CompositeSink({"files": files}))
    assert len(got) == 1 and got[0][1] != threading.get_ident()  # on the output worker
    grids, final = got[0][0], files.final
    assert final is not None and final.grids is not None and "fused" not in grids
    assert set(grids) == set(final.grids) - {"fused"}
    assert all(grids[k] is final.grids[k] for k in grids)  # the very arrays written
    inline = ReconPipeline.from_config(
        load_config(overrides=[*CFG, "output.threads=false"]),
        hilbert=FakeHilbert(),
        prior=FakePrior(),
    )
    got.clear()
    inline.run(side_pass(5), CompositeSink({"files": Files()}))
    assert got == []  # threads off: the old order, nothing handed on early
