"""scripts/eval_gate.py re-fuses a run's stored expert grids with the run's own fusion."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from hfrecon.cli import run

ROOT = Path(__file__).parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
WEIGHTS = ROOT / "hfrecon" / "prior" / "weights" / "aircraft.pt"


def _eval_gate():
    sys.path.insert(0, str(ROOT / "scripts"))
    spec = importlib.util.spec_from_file_location("eval_gate", ROOT / "scripts" / "eval_gate.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.skipif(not (TINY.exists() and WEIGHTS.exists()), reason="needs tiny.mcap + weights")
def test_refuse_is_the_stored_fused_grid(tmp_path, torch_one_thread):
    """With the blind cells' lift off (it needs the flow), the run's rule over its experts with
    the replayed free grid, meshed and tie-ordered, is the stored fused grid, bit for bit; the
    old `poe_x_prior` re-fusion is not."""
    from hfrecon import fusion
    from hfrecon.evaluation import runs
    from hfrecon.meshing import Mesher
    from hfrecon.prior import ShapePrior

    preset = ["-p", str(TINY.with_suffix(".target.toml")), "-p", str(ROOT / "pipelines/ci.toml")]
    # the gate off: the prior is fused at weight 1 (20 frames of tiny leave it out otherwise)
    sets = ["--set", "prior.blind_prior=false", "--set", "prior.gate=false", "--max-frames", "20"]
    assert run(["process", str(TINY), "--out", str(tmp_path), *preset, *sets]) == 0
    eg = _eval_gate()
    r = runs.load_run(tmp_path)
    cfg = runs.run_config(r)
    prior = ShapePrior.from_config(cfg.prior)
    dec, free = eg.gate_decision(r, cfg, prior)
    assert free is not None and free.shape == r.grids["fused"].shape and free.min() < 1.0
    weight = float(r.summary["prior_gate"]["final"]["weight"])
    assert dec["weight"] == weight == 1.0 and "prior" in cfg.fusion.experts
    mesher = Mesher.from_config(cfg.meshing)
    grids, mask = r.grids, r.target_mask
    refused = eg.refuse(cfg, mesher, grids, mask, weight, free)
    np.testing.assert_array_equal(refused, grids["fused"])
    old = fusion.fuse(grids, mask, fusion.poe_x_prior, ["hilbert", "prior", "mirror"],
                      prior_weight=weight)  # fmt: skip
    assert not np.array_equal(mesher.surface_grid(old, mask), grids["fused"])
