"""Loading official PointFlow checkpoints: layouts, dtypes, config inference, clear refusals."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from hfrecon.errors import CheckpointError
from hfrecon.prior.checkpoint import (
    extract_state_dict,
    infer_config,
    load_pointflow_checkpoint,
    load_prior_weights,
    model_from_state_dict,
    save_prior_weights,
)
from hfrecon.prior.pointflow import PointFlowModel

DATA = Path(__file__).parent / "data" / "pointflow"


class Payload:
    """A custom class: pickling it into a checkpoint must make loading refuse the file."""

    def __reduce__(self):
        return (print, ("this must never run",))


def _fake(shapes: dict) -> dict:
    return {
        k: torch.zeros(v, dtype=torch.int64 if k.endswith("tracked") else torch.float32)
        for k, v in shapes.items()
    }


@pytest.mark.parametrize("name", ["", "_dataparallel"])
def test_airplane_keys_infer_the_official_architecture(name):
    shapes = json.loads((DATA / f"state_dict_keys_airplane{name}.json").read_text())
    sd = extract_state_dict(_fake(shapes))
    cfg = infer_config(sd)
    assert cfg["zdim"] == 128 and cfg["dims"] == [512, 512, 512] and cfg["num_blocks"] == 1
    assert cfg["use_latent_flow"] and cfg["latent_dims"] == [256, 256] and cfg["batch_norm"]
    assert not cfg["deterministic_encoder"]
    own = {k: list(v.shape) for k, v in PointFlowModel(**cfg).state_dict().items()}
    plain = json.loads((DATA / "state_dict_keys_airplane.json").read_text())
    assert own == plain  # same keys, same shapes, nothing extra
    model_from_state_dict(sd)  # loads without complaint


def _small_sd():
    return torch.load(DATA / "pf_small_nb2_state_dict.pt", map_location="cpu", weights_only=True)


@pytest.mark.parametrize("layout", ["flat", "module", "model", "training"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_layouts_and_dtypes_load(tmp_path, layout, dtype):
    sd = {k: v.to(dtype) if v.is_floating_point() else v for k, v in _small_sd().items()}
    if layout == "module":
        sd = {k.replace(".", ".module.", 1): v for k, v in sd.items()}
    obj = {"flat": sd, "module": sd, "model": {"model": sd}}.get(layout)
    if layout == "training":
        obj = {"epoch": 10, "model": sd, "optimizer": {"state": {}, "param_groups": []}}
    torch.save(obj, tmp_path / "ck.pt")
    model = load_pointflow_checkpoint(tmp_path / "ck.pt", dtype=torch.float64)
    assert model.config()["num_blocks"] == 2 and model.config()["zdim"] == 16
    f = np.load(DATA / "pf_small_nb2_fixture.npz")
    m = model.encode(torch.as_tensor(f["x"]))[0].detach().numpy()
    atol = 1e-10 if dtype == torch.float64 else 1e-4
    np.testing.assert_allclose(m, f["enc_mean"], atol=atol)


def test_pickled_object_is_refused(tmp_path, capsys):
    torch.save({"model": _small_sd(), "args": Payload()}, tmp_path / "evil.pt")
    with pytest.raises(CheckpointError, match="pickled Python objects"):
        load_pointflow_checkpoint(tmp_path / "evil.pt")
    assert "must never run" not in capsys.readouterr().out


def test_not_a_checkpoint(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="not a readable"):
        load_pointflow_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="no such"):
        load_pointflow_checkpoint(tmp_path / "missing.pt")
    torch.save({"x": torch.zeros(3)}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a PointFlow"):
        load_pointflow_checkpoint(tmp_path / "other.pt")


def test_misfits_are_named():
    sd = _small_sd()
    cfg = infer_config(sd)
    bad = dict(sd)
    del bad["point_cnf.chain.1.odefunc.diffeq.layers.0._hyper_gate.bias"]
    bad["encoder.extra"] = torch.zeros(2)
    bad["point_cnf.chain.0.running_var"] = torch.zeros(4)
    with pytest.raises(CheckpointError) as e:
        model_from_state_dict(bad, cfg)
    msg = str(e.value)
    assert "missing: point_cnf.chain.1.odefunc.diffeq.layers.0._hyper_gate.bias" in msg
    assert "unexpected: encoder.extra" in msg
    assert "point_cnf.chain.0.running_var (4,) vs model (3,)" in msg
    with pytest.raises(CheckpointError, match="shape"):
        model_from_state_dict(sd, {**cfg, "dims": [64, 32]})


def test_hfrecon_weights_round_trip(tmp_path):
    model = PointFlowModel(
        zdim=8,
        dims=(16,),
        batch_norm=False,
        deterministic_encoder=True,
        train_T=False,
        time_length=1.0,
    )
    norm = {"R_model_target": np.eye(3).tolist(), "mean": [0.1, 0, 0], "std": 0.2}
    save_prior_weights(tmp_path / "w.pt", model, norm, card={"name": "test"})
    w = load_prior_weights(tmp_path / "w.pt", dtype=torch.float64)
    assert w["model"].config() == model.config() and w["card"] == {"name": "test"}
    assert float(w["model"].point_cnf.cnfs()[0].end_time) == pytest.approx(1.0)
    inferred = load_pointflow_checkpoint(tmp_path / "w.pt").config()  # from keys alone
    keys = ("zdim", "dims", "num_blocks", "batch_norm", "deterministic_encoder", "train_T")
    assert {k: inferred[k] for k in keys} == {k: model.config()[k] for k in keys}
    np.testing.assert_allclose(w["normalisation"][1], [0.1, 0, 0])
    bad = {**norm, "R_model_target": (2 * np.eye(3)).tolist()}
    with pytest.raises(CheckpointError, match="not a rotation"):
        save_prior_weights(tmp_path / "b.pt", model, bad)
    blob = torch.load(tmp_path / "w.pt", weights_only=True)
    torch.save({**blob, "normalisation": bad}, tmp_path / "b.pt")
    with pytest.raises(CheckpointError, match="not a rotation"):
        load_prior_weights(tmp_path / "b.pt")
    torch.save({**blob, "format": "other/2"}, tmp_path / "f.pt")
    with pytest.raises(CheckpointError, match="expected hfrecon-prior/1"):
        load_prior_weights(tmp_path / "f.pt")
    torch.save(_small_sd(), tmp_path / "pf.pt")
    with pytest.raises(CheckpointError, match="without normalisation"):
        load_prior_weights(tmp_path / "pf.pt")
    assert load_prior_weights(tmp_path / "pf.pt", normalisation=norm)["model"].zdim == 16
