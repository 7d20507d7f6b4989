"""The serial tail after the final P_g (issue 18, sixteenth session): with `output.threads` the
blind cells' flow and ridge start beside the final fusion (`fusion_blind.plan_ahead`), and the
final target mesh is made beside the tie order (`final_mesh.TargetMeshes`) instead of in the
grid files' sink; the final result and the written files are the same bytes either way."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from pipeline_fakes import FakeHilbert, FakePrior, assert_same_result, side_pass
from test_fusion_blind_ahead import SETTINGS, ShellPrior, _unknown_mirror
from test_pipeline_overlap import SMALL

from hfrecon import final_mesh, fusion, fusion_blind, meshing
from hfrecon.config import load_config
from hfrecon.io.sinks import CompositeSink, GridFileSink
from hfrecon.pipeline import ReconPipeline

WAIT_S = 30.0  # how long the final fusion waits for the blind cells' flow to start
REAL_BLIND = fusion_blind.band_cells, fusion.fuse
REAL = meshing.Mesher.target, GridFileSink.finish  # before any test wraps them


def _blind(monkeypatch, threads: bool, hold: bool):
    """(the events in order, the final result); with `hold`, the final fusion waits (WAIT_S at
    most) for the blind cells' flow to start."""
    cfg = load_config(overrides=[*SETTINGS, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(
        cfg, hilbert=FakeHilbert(), prior=ShellPrior(), mirror=_unknown_mirror
    )
    for f in side_pass(6):
        pipe.step(f)
    ending, started, events = threading.Event(), threading.Event(), []
    real_band, real_fuse = REAL_BLIND

    def band(*a, **k):
        events.append("blind cells")
        started.set()
        return real_band(*a, **k)

    def fuse(*a, **k):
        if ending.is_set() and hold:
            started.wait(WAIT_S)
        out = real_fuse(*a, **k)
        if ending.is_set():
            events.append("final fusion")
        return out

    monkeypatch.setattr(fusion_blind, "band_cells", band)
    monkeypatch.setattr(fusion, "fuse", fuse)
    ending.set()
    final = pipe.finish()
    return events, final, pipe


def test_the_blind_cells_flow_starts_beside_the_final_fusion(monkeypatch):
    events0, inline, p0 = _blind(monkeypatch, threads=False, hold=False)
    assert events0 == ["final fusion", "blind cells"]  # inline: one after the other
    events, ahead, p1 = _blind(monkeypatch, threads=True, hold=True)
    assert events == ["blind cells", "final fusion"]  # not after that fusion
    assert_same_result(inline, ahead)
    assert p0.counts == p1.counts and p1.counts["blind_raised"] > 0


def _files(tmp_path, monkeypatch, threads: bool, ahead: bool):
    """(the files' bytes, where `Mesher.target` ran: "sink" or "pipeline"), the grid files of a
    run with the tie order (counts fused), its target mesh `ahead` or made in the sink."""
    cfg = load_config(overrides=[*SMALL, f"output.threads={str(threads).lower()}"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    out = tmp_path / f"{threads}-{ahead}"
    out.mkdir()
    paths = [out / "t.fused.npz", out / "t.fused.ply", out / "t.scene.ply"]
    mesher = final_mesh.for_files(pipe) if ahead else pipe.mesher
    files = GridFileSink(paths[0], paths[1], pipe.workspace, mesher=mesher, scene_ply_path=paths[2])
    where, in_sink = [], threading.local()
    real_target, real_finish = REAL

    def target(self, *a, **k):
        where.append("sink" if getattr(in_sink, "on", False) else "pipeline")
        return real_target(self, *a, **k)

    def finish(self, final):
        in_sink.on = True
        try:
            return real_finish(self, final)
        finally:
            in_sink.on = False

    monkeypatch.setattr(meshing.Mesher, "target", target)
    monkeypatch.setattr(GridFileSink, "finish", finish)
    final = []
    sinks = CompositeSink({"files": files})
    monkeypatch.setattr(
        sinks, "finish", lambda r: (final.append(r), CompositeSink.finish(sinks, r))
    )
    pipe.run(side_pass(12), sinks)
    assert final and final[0].grids is not None
    return [p.read_bytes() for p in paths], where, final[0], pipe


@pytest.mark.parametrize("threads", [False, True])
def test_the_final_target_mesh_is_made_beside_the_tie_order_with_the_same_bytes(
    tmp_path, monkeypatch, threads
):
    want, where0, final0, _ = _files(tmp_path, monkeypatch, threads, ahead=False)
    got, where, final, pipe = _files(tmp_path, monkeypatch, threads, ahead=True)
    assert where0 == ["sink"] and where == ["pipeline"]  # made before the sink's finish
    assert got == want  # fused.npz, fused.ply, scene.ply
    assert final.grids is not None and final0.grids is not None
    # the tie order changed the written grid here, so the mesh was handed on for its order
    spec = final.grid
    assert spec is not None
    meshes = pipe._target_meshes
    assert isinstance(meshes, final_mesh.TargetMeshes) and meshes.made
    assert any(g is final.grids["fused"] for g in meshes.made[0])
    assert not np.array_equal(meshes.made[0][0], final.grids["fused"])


def test_a_level_under_a_half_is_meshed_again_for_the_tie_order():
    cfg = load_config(overrides=[*SMALL, "meshing.level=0.4", "meshing.ridge=false"])
    pipe = ReconPipeline.from_config(cfg, hilbert=FakeHilbert(), prior=FakePrior())
    meshes = final_mesh.for_files(pipe)
    grid = np.zeros((4, 4, 4), np.float32)
    ordered = grid.copy()
    spec = pipe.workspace.spec()
    mask = np.ones(grid.shape, bool)
    meshes.make(grid, spec, mask)
    meshes.same_mesh(grid, ordered)
    assert not meshes.tie_safe() and not any(g is ordered for g in meshes.made[0])
