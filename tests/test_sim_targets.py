"""The primitive targets of hfrecon/sim/targets.py: scaled, symmetric, closed, and accepted by
name by `simulate_dive` / `hfrecon simulate`."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from hfrecon.sim.targets import NAMED_TARGETS, named_target


@pytest.mark.parametrize("name", sorted(NAMED_TARGETS))
def test_named_target_is_scaled_symmetric_and_closed(name):
    mesh = named_target(name, 12.0)
    assert mesh is not None
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    assert hi[0] - lo[0] == pytest.approx(12.0)
    assert np.allclose(lo + hi, 0.0, atol=1e-9)  # centred on its box
    # mirror-symmetric about y = 0 (the mirror expert's default plane): every vertex has its image
    v = np.round(mesh.vertices, 9)
    image = v * [1, -1, 1]
    assert {tuple(p) for p in image} <= {tuple(p) for p in v}
    parts = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True).split(only_watertight=False)
    assert len(parts) > 0
    for part in parts:
        assert part.is_watertight and part.area > 0


def test_unknown_name_or_existing_file_is_not_a_named_target(tmp_path, monkeypatch):
    assert named_target("no-such-target") is None
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ship-hull").write_text("a file of that name wins")
    assert named_target("ship-hull") is None


def test_simulate_accepts_a_primitive_name(tmp_path):
    from hfrecon.cli import run

    out = tmp_path / "box.mcap"
    argv = ["simulate", "box-structure", "--out", str(out), "--length", "6", "--duration", "1",
            "--beams", "16", "--elevation-samples", "2", "--seabed-size", "20"]  # fmt: skip
    assert run(argv) == 0
    assert out.stat().st_size > 0
    target = (tmp_path / "box.target.toml").read_text()
    assert "from box-structure" in target and "size = [" in target


@pytest.mark.parametrize("name", ["tug-boat", "barge", "domed-cylinder", "container-pile"])
def test_new_primitives_face_outwards_and_are_not_the_old_shapes(name):
    # issue 17's held-out shapes (pipelines/suite-nonair.toml): every closed part encloses a
    # positive volume (outward faces), and the box's proportions differ from both old targets
    mesh = named_target(name, 1.0)
    assert mesh is not None
    parts = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True).split(only_watertight=False)
    assert all(part.volume > 0 for part in parts)
    extent = mesh.vertices.max(0) - mesh.vertices.min(0)
    for old in ("ship-hull", "box-structure"):
        ref = named_target(old, 1.0)
        assert ref is not None
        assert np.abs(extent - (ref.vertices.max(0) - ref.vertices.min(0))).max() > 0.05
