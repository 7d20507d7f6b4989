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


# ShapePrior settings with the tight dopri5 tolerances the prior's tests compare values at
TIGHT = dict(
    atol=1e-5, rtol=1e-5, occupancy_tol=3e-4, threads=0, solver="dopri5", occupancy_solver="dopri5"
)


def small_model() -> PointFlowModel:
    """pf_small (float64, eval mode) with its non-trivial weights."""
    model = PointFlowModel(zdim=16, dims=(32, 32)).double().eval()
    sd = torch.load(DATA / "pf_small_state_dict.pt", map_location="cpu", weights_only=True)
    model.load_state_dict(sd)
    return model


def small_fixture(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """pf_small's encoder mean of shape 0, its first `n` query points and their exact log p."""
    f = np.load(DATA / "pf_small_fixture.npz")
    return f["enc_mean"][0], f["q"][0][:n], f["logp_q_exact"][0][:n]


def save_small_prior(folder: Path) -> Path:
    """pf_small's non-trivial weights, saved in the hfrecon format with a compact normalisation."""
    model = small_model()
    norm = {"R_model_target": np.eye(3).tolist(), "mean": list(-STD * CENTRE_MODEL), "std": STD}
    path = Path(folder) / "small.pt"
    save_prior_weights(path, model, norm, card={"name": "pf_small"})
    return path
