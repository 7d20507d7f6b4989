"""Exact log-density: batch/chunk independence and the calibrated occupancy map."""

import copy

import numpy as np
import pytest
import torch
from prior_fakes import small_fixture, small_model

from hfrecon.errors import CheckpointError, ConfigError
from hfrecon.prior import density as D
from hfrecon.prior.calibration import calibrate

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def small():
    return (small_model(), *small_fixture(8))


def test_value_does_not_depend_on_batch_or_chunk(small):
    model, z, q, ref = small  # ref: the reference's exact trace at tol 1e-12
    tol = 1e-6
    alone = np.array([D.log_density(model, z, p[None], atol=tol, rtol=tol)[0].item() for p in q])
    solo_err = np.abs(alone - ref).max()
    perm = np.random.default_rng(0).permutation(len(q))
    easy = np.repeat(q[:1], 200, axis=0)  # many copies of one point share the batch
    runs = {
        "full": D.log_density(model, z, q, atol=tol, rtol=tol).numpy(),
        "chunk7": D.log_density(model, z, q, atol=tol, rtol=tol, chunk=7).numpy(),
        "shuffled": D.log_density(model, z, q[perm], atol=tol, rtol=tol).numpy()[np.argsort(perm)],
        "crowded": D.log_density(model, z, np.concatenate([easy, q]), atol=tol, rtol=tol).numpy()[
            200:
        ],
    }
    for name, v in runs.items():
        # a shared batch never makes a point less accurate than solving it alone ...
        assert np.abs(v - ref).max() <= 2 * solo_err + 1e-9, name
        # ... so any two batchings agree to the solver's own error at this tolerance
        assert np.abs(v - alone).max() <= 3 * solo_err + 1e-9, name
    assert solo_err < 1e-4


def test_per_point_norm_is_worst_point():
    err = torch.tensor([[1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 2.0]])
    assert D.per_point_max_norm(err).item() == pytest.approx(1.0)
    err[0] = 3.0
    assert D.per_point_max_norm(err).item() == pytest.approx(3.0)


def test_standard_normal_constants():
    y = torch.zeros(2, 3, dtype=torch.float64)
    assert D.std_normal_logpdf(y)[0].item() == pytest.approx(-1.5 * np.log(2 * np.pi))
    assert D.std_normal_logpdf(y, True)[0].item() == pytest.approx(-4.5 * np.log(2 * np.pi))


def test_calibration_level_holds_the_mass():
    lp = np.random.default_rng(0).normal(-3.0, 2.0, 10000)
    cal = calibrate(lp, 0.9)
    assert np.mean(lp >= cal.level) == pytest.approx(0.9, abs=1e-3)
    assert cal(np.array([cal.level]))[0] == pytest.approx(0.5)
    dense = np.quantile(lp, 0.55)
    assert cal(np.array([dense]))[0] == pytest.approx(0.9, abs=1e-9)
    grid = np.linspace(-30, 10, 401)
    p = cal(grid)
    assert np.all(np.diff(p) > 0) and p.min() >= 0 and p.max() <= 1
    assert cal.logp_at(0.01) == pytest.approx(grid[np.argmin(np.abs(p - 0.01))], abs=0.1)


def test_calibration_rejects_bad_input():
    with pytest.raises(CheckpointError, match="finite"):
        calibrate(np.full(100, np.nan), 0.9)
    with pytest.raises(ConfigError, match="mass"):
        calibrate(np.zeros(100), 1.5)


def test_trace_in_place_path_is_the_autograd_path_bit_for_bit(small):
    """`forward_with_trace` without autograd (in place, the run's path: its first tangent made
    contiguous, its last layer one mv) gives the bits of the path with autograd, float32 and
    float64, for any number of points; and the trace is the Jacobian's."""
    model = small[0]
    net = model.point_cnf.cnfs()[0].odefunc.diffeq
    gen = torch.Generator().manual_seed(3)
    for dtype in (torch.float32, torch.float64):
        m = copy.deepcopy(net).to(dtype)
        for n in (1, 5, 300):
            x = torch.randn(n, 3, generator=gen, dtype=dtype)
            c = torch.randn(m.layers[0]._hyper_gate.in_features, generator=gen, dtype=dtype)
            with torch.no_grad():
                f, tr = m.forward_with_trace(c, x)
            f2, tr2 = m.forward_with_trace(c, x)
            assert torch.equal(f, f2.detach()) and torch.equal(tr, tr2.detach())
            J = torch.func.vmap(torch.func.jacrev(lambda p, m=m, c=c: m(c, p)))(x)
            want = J.diagonal(dim1=1, dim2=2).sum(-1).detach()
            tol = 1e-4 if dtype == torch.float32 else 1e-10
            assert torch.allclose(tr, want, atol=tol, rtol=tol)
