"""Conformance of hfrecon's PointFlow-compatible model to the reference PointFlow fixtures."""

from pathlib import Path

import numpy as np
import pytest
import torch

from hfrecon.prior import density as D
from hfrecon.prior.pointflow import PointFlowModel

DATA = Path(__file__).parent / "data" / "pointflow"


pytestmark = pytest.mark.usefixtures("torch_one_thread")


MODELS = {"pf_small": 1, "pf_small_nb2": 2}


@pytest.fixture(scope="module", params=sorted(MODELS))
def ref(request):
    name = request.param
    model = PointFlowModel(zdim=16, dims=(32, 32), num_blocks=MODELS[name]).double().eval()
    sd = torch.load(DATA / f"{name}_state_dict.pt", map_location="cpu", weights_only=True)
    model.load_state_dict(sd)
    return model, dict(np.load(DATA / f"{name}_fixture.npz"))


def test_encoder_mean_matches(ref):
    model, f = ref
    np.testing.assert_allclose(D.encode_mean(model, f["x"]).numpy(), f["enc_mean"], atol=1e-10)
    logvar = model.encode(torch.as_tensor(f["x"]))[1].detach().numpy()
    np.testing.assert_allclose(logvar, f["enc_logvar"], atol=1e-10)


def test_end_times_read_from_weights(ref):
    model, f = ref
    T = [c.end_time.item() for c in model.point_cnf.cnfs()]
    np.testing.assert_allclose(T, f["T_end_point_cnf"], rtol=1e-12)


def test_log_density_matches_exact_reference(ref):
    model, f = ref
    for b in range(f["q"].shape[0]):
        z, q = f["enc_mean"][b], f["q"][b]
        lp = D.log_density(model, z, q, atol=1e-8, rtol=1e-8).numpy()
        np.testing.assert_allclose(lp, f["logp_q_exact"][b], atol=1e-5, rtol=0)
        lp_off = D.log_density(model, z, q, atol=1e-8, rtol=1e-8, official_const=True).numpy()
        np.testing.assert_allclose(lp_off, f["logp_q_exact_officialconst"][b], atol=1e-5, rtol=0)
        np.testing.assert_allclose(lp.sum(), f["logp_q_exact_sum_per_shape"][b], atol=1e-3)


def test_stage_outputs_and_delta_logp(ref):
    model, f = ref
    stages: list[torch.Tensor] = []
    y, delta = D.flow_to_gaussian(
        model, f["enc_mean"][0], f["q"][0], atol=1e-8, rtol=1e-8, stages=stages
    )
    assert len(stages) == len(model.point_cnf.chain)
    for i, s in enumerate(stages):
        np.testing.assert_allclose(s[:, :3].numpy(), f[f"q_stage{i}_out"][0], atol=1e-6)
        np.testing.assert_allclose(s[:, 3].numpy(), f[f"q_stage{i}_delta_logp"][0], atol=1e-6)
    np.testing.assert_allclose(y.numpy(), f["y_q_exact"][0], atol=1e-6)
    np.testing.assert_allclose(delta.numpy(), f["delta_logp_q_exact"][0], atol=1e-6)


def test_decode_matches_reference_and_round_trips(ref):
    model, f = ref
    for b in range(f["w"].shape[0]):
        z, w = f["enc_mean"][b], f["w"][b]
        x, lpx = D.decode(model, z, w, atol=1e-8, rtol=1e-8)
        np.testing.assert_allclose(x.numpy(), f["x_dec_exact"][b], atol=1e-5, rtol=0)
        np.testing.assert_allclose(lpx.numpy(), f["logp_x_dec_via_reverse"][b], atol=1e-5)
        w_back, _ = D.flow_to_gaussian(model, z, x, atol=1e-8, rtol=1e-8)
        np.testing.assert_allclose(w_back.numpy(), w, atol=1e-6)
        lp_fwd = D.log_density(model, z, x, atol=1e-8, rtol=1e-8).numpy()
        np.testing.assert_allclose(lp_fwd, lpx.numpy(), atol=1e-5)
        y, _ = D.flow_to_gaussian(model, z, f["q"][b], atol=1e-8, rtol=1e-8)
        q_back, _ = D.decode(model, z, y, atol=1e-8, rtol=1e-8)  # inverse(forward(q)) == q
        np.testing.assert_allclose(q_back.numpy(), f["q"][b], atol=1e-6)


def test_exact_trace_equals_autograd_jacobian(ref):
    model, _ = ref
    net = model.point_cnf.cnfs()[0].odefunc.diffeq
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(7, 3, generator=gen, dtype=torch.float64)
    c = torch.randn(17, generator=gen, dtype=torch.float64)
    f, tr = net.forward_with_trace(c, x)
    J = torch.func.vmap(torch.func.jacrev(lambda p: net(c, p)))(x)
    np.testing.assert_allclose(f.detach().numpy(), net(c, x).detach().numpy(), atol=1e-14)
    np.testing.assert_allclose(
        tr.detach().numpy(), J.diagonal(dim1=1, dim2=2).sum(-1).detach().numpy(), atol=1e-12
    )
