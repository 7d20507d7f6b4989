"""The prior's files: the weights file (one writer, one loader, no pickle), the training
checkpoint, the FlightGear data root, point-cloud files and `prior complete`'s stages."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from hfrecon.errors import CheckpointError, ConfigError, InputError, OutputError
from hfrecon.prior.checkpoint import (
    DEFAULT_WEIGHTS,
    WEIGHTS_FORMAT,
    load_prior_weights,
    resolve_weights,
    save_prior_weights,
)
from hfrecon.prior.pointflow import PointFlowModel

NORM = {"R_model_target": np.eye(3).tolist(), "mean": [0.1, -0.2, 0.0], "std": 0.3}


class Payload:
    """Pickled into a file, loading must refuse it before this runs."""

    def __reduce__(self):
        return (os.mkdir, ("/tmp/hfrecon-payload-ran",))


def _model():
    torch.manual_seed(0)
    return PointFlowModel(zdim=8, dims=(16,), batch_norm=False, deterministic_encoder=True)


def test_weights_round_trip_is_exact_and_plain(tmp_path):
    model = _model()
    path = tmp_path / "sub" / "w.pt"  # the writer makes the folder
    card = {"steps": np.int64(3), "path": str(tmp_path), "t": (1, 2)}
    save_prior_weights(path, model, NORM, calibration={"calibration_samples": 64}, card=card)
    assert os.listdir(path.parent) == ["w.pt"]
    blob = torch.load(path, weights_only=True)  # plain containers and tensors only
    assert blob["format"] == WEIGHTS_FORMAT and blob["card"]["t"] == [1, 2]
    w = load_prior_weights(path)
    for k, v in model.state_dict().items():
        assert torch.equal(w["model"].state_dict()[k], v), k
    R, mean, std = w["normalisation"]
    np.testing.assert_array_equal(mean, NORM["mean"])
    assert std == NORM["std"] and w["calibration"] == {"calibration_samples": 64}
    with pytest.raises(OutputError, match="plain JSON"):
        save_prior_weights(tmp_path / "x.pt", model, NORM, card={"bad": object()})
    assert not (tmp_path / "x.pt").exists() and not (tmp_path / "x.pt.partial").exists()


def test_weights_with_a_pickle_payload_are_refused(tmp_path):
    blob = torch.load(_saved(tmp_path), weights_only=True)
    torch.save({**blob, "card": Payload()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match="refusing to load.*pickled Python objects"):
        load_prior_weights(tmp_path / "evil.pt")
    assert not os.path.exists("/tmp/hfrecon-payload-ran")


def _saved(tmp_path):
    path = tmp_path / "w.pt"
    save_prior_weights(path, _model(), NORM)
    return path


def test_default_weights_resolve():
    assert resolve_weights("default") == DEFAULT_WEIGHTS and DEFAULT_WEIGHTS.is_file()
    assert str(resolve_weights("x/y.pt")) == "x/y.pt"


def test_training_checkpoint_is_read_without_pickle(tmp_path):
    from hfrecon.prior.recipe import PriorRecipe
    from hfrecon.prior.train import build_model, load_checkpoint, save_checkpoint

    recipe = PriorRecipe.model_validate({"model": {"zdim": 4, "dims": [8]}})
    model = build_model(recipe.model, 0)
    opt = torch.optim.Adam(model.parameters())
    from hfrecon.prior.dataset import Normalisation

    norm = Normalisation(np.eye(3), np.zeros(3), 1.0)
    save_checkpoint(tmp_path / "c.pt", model, opt, 3, [0.5, 0.25], recipe, norm)
    ck = load_checkpoint(tmp_path / "c.pt")
    assert ck["step"] == 3 and ck["losses"] == [0.5, 0.25]
    torch.save({**ck, "recipe": Payload()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match="pickled.*drop --resume"):
        load_checkpoint(tmp_path / "evil.pt")
    torch.save({"x": torch.zeros(1)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a training checkpoint"):
        load_checkpoint(tmp_path / "other.pt")


def _split(tmp_path, files):
    split = tmp_path / "split.json"
    split.write_text(json.dumps({"root": "usr/share/AI", "train": files[:1], "val": files[1:]}))
    return split


def test_data_root_is_required_and_says_how_to_get_the_meshes(tmp_path):
    from hfrecon.prior.recipe import DataRecipe, data_paths

    with pytest.raises(ConfigError, match=r"apt-get download flightgear-data-ai && dpkg -x"):
        data_paths(DataRecipe(split=str(_split(tmp_path, ["a/a.ac", "b/b.ac"]))))
    unpacked = tmp_path / "deb"
    (unpacked / "usr/share/AI/a").mkdir(parents=True)
    (unpacked / "usr/share/AI/a/a.ac").write_text("AC3Db\n")
    data = DataRecipe(split=str(tmp_path / "split.json"), root=str(unpacked))
    with pytest.raises(InputError, match=r"1 of the 2 meshes .* missing \(first: b/b.ac\).*--data"):
        data_paths(data)
    (unpacked / "usr/share/AI/b").mkdir()
    (unpacked / "usr/share/AI/b/b.ac").write_text("AC3Db\n")
    inner = unpacked / "usr/share/AI"
    # the folder dpkg -x unpacked into and the AI folder itself name the same files
    assert data_paths(data) == {"train": [inner / "a/a.ac"], "val": [inner / "b/b.ac"]}
    assert data_paths(DataRecipe(split=data.split, root=str(inner))) == data_paths(data)


def test_cli_train_without_data_root_is_one_line(tmp_path, capsys):
    from hfrecon.cli import run

    recipe = tmp_path / "r.toml"
    recipe.write_text(f'[data]\nsplit = "{_split(tmp_path, ["a.ac"])}"\n')
    assert run(["prior", "train", "--pipeline", str(recipe)]) == 1
    err = capsys.readouterr().err
    assert "dpkg -x flightgear-data-ai_*.deb DIR" in err and "Traceback" not in err
    code = run(["prior", "train", "-p", str(recipe), "--data-root", str(tmp_path / "none")])
    assert code == 1 and "1 of the 1 meshes" in capsys.readouterr().err


def test_cloud_files_round_trip(tmp_path):
    from hfrecon.prior.cloud_io import read_cloud, write_cloud

    pts = np.random.default_rng(0).normal(size=(50, 3))
    write_cloud(tmp_path / "a.npy", pts)
    np.testing.assert_array_equal(read_cloud(tmp_path / "a.npy"), pts)
    write_cloud(tmp_path / "d" / "a.ply", pts)
    np.testing.assert_allclose(read_cloud(tmp_path / "d" / "a.ply"), pts, atol=1e-6)
    with pytest.raises(OutputError, match=".npy or .ply"):
        write_cloud(tmp_path / "a.txt", pts)
    (tmp_path / "bad.npy").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a readable point cloud"):
        read_cloud(tmp_path / "bad.npy")
    assert sorted(os.listdir(tmp_path)) == ["a.npy", "bad.npy", "d"]


def test_complete_cloud_reports_its_stages(tmp_path):
    from hfrecon.config import PriorConfig
    from hfrecon.prior.complete_cloud import complete_cloud

    weights = _saved(tmp_path)
    cloud = tmp_path / "half.npy"
    pts = np.random.default_rng(1).normal(0, 1, (200, 3)) * [2, 1, 0.3]
    np.save(cloud, pts[pts[:, 1] > 0])
    stages = []
    c = PriorConfig()
    r = complete_cloud(
        cloud,
        weights=weights,
        out=None,
        truth=cloud,
        length=None,
        n=32,
        temperature=0.8,
        seed=0,
        atol=c.atol,
        rtol=c.rtol,
        chunk=c.chunk,
        on_stage=stages.append,
    )
    assert stages[0] == "reading the clouds" and stages[-1].startswith("writing")
    assert any("decoding 32 samples" in s for s in stages)
    assert np.load(r.cloud).shape == (32, 3) and r.figure.is_file() and "f@0.02" in r.scores
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".partial")]
