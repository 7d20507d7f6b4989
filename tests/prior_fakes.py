"""The small PointFlow of tests/data/pointflow (pf_small) as hfrecon prior weights."""

from pathlib import Path

import numpy as np
import torch

from hfrecon.prior.checkpoint import save_prior_weights
from hfrecon.prior.pointflow import PointFlowModel

DATA = Path(__file__).parent / "data" / "pointflow"
STD = 0.03
# the pf_small shape is centred near (0.35, 0.18, 0.83) in model units; this puts it at the centre
CENTRE_MODEL = np.array([0.35, 0.18, 0.83])


def save_small_prior(folder: Path) -> Path:
    """pf_small's non-trivial weights, saved in the hfrecon format with a compact normalisation."""
    model = PointFlowModel(zdim=16, dims=(32, 32)).double()
    sd = torch.load(DATA / "pf_small_state_dict.pt", map_location="cpu", weights_only=True)
    model.load_state_dict(sd)
    norm = {"R_model_target": np.eye(3).tolist(), "mean": list(-STD * CENTRE_MODEL), "std": STD}
    path = Path(folder) / "small.pt"
    save_prior_weights(path, model, norm, card={"name": "pf_small"})
    return path
