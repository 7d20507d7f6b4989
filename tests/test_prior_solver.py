"""The prior's fixed-grid ODE solvers: grammar, batch independence, convergence, trace-free
positions, and the config's one-line errors."""

import numpy as np
import pytest
import torch
from prior_fakes import small_fixture, small_model

from hfrecon.config import PriorConfig, load_config
from hfrecon.errors import ConfigError
from hfrecon.prior import density as D

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def small():
    return (small_model(), *small_fixture(16))


@pytest.mark.parametrize(
    ("name", "method", "nodes"),
    [
        ("rk4:4", "rk4", [0.0, 0.25, 0.5, 0.75, 1.0]),
        ("euler:2", "euler", [0.0, 0.5, 1.0]),
        ("midpoint:3", "midpoint", [0.0, 1 / 3, 2 / 3, 1.0]),
    ],
)
def test_fixed_grid_nodes(name, method, nodes):
    m, opts = D.solver_options(name)
    assert m == method and "norm" not in opts
    g = opts["grid_constructor"](None, None, torch.tensor([0.0, 1.0], dtype=torch.float64))
    assert np.allclose(g.numpy(), nodes)
    # a reversed solve (decoding; torchdiffeq negates the clock)
    r = opts["grid_constructor"](None, None, torch.tensor([-1.0, -0.0], dtype=torch.float64))
    assert np.allclose(r.numpy(), [-x for x in nodes[::-1]])
    assert r[0] == -1.0 and r[-1] == 0.0


def test_adaptive_solver_keeps_the_per_point_norm():
    assert D.solver_options("dopri5") == ("dopri5", {"norm": D.per_point_max_norm})


@pytest.mark.parametrize("bad", ["rk4", "rk4:0", "rk4:x", "rk4:-1", "rk4:4:2", "dopri5:4"])
def test_bad_solver_names(bad):
    with pytest.raises(ValueError, match="solver"):
        D.solver_options(bad)


def test_fixed_grid_value_is_the_same_bits_in_any_batch(small):
    model, z, q, _ = small
    m = "rk4:3"
    perm = np.random.default_rng(0).permutation(len(q))
    easy = np.repeat(q[:1], 200, axis=0)
    full = D.log_density(model, z, q, method=m).numpy()
    alone = np.array([D.log_density(model, z, p[None], method=m)[0].item() for p in q])
    chunk7 = D.log_density(model, z, q, chunk=7, method=m).numpy()
    shuffled = D.log_density(model, z, q[perm], method=m).numpy()[np.argsort(perm)]
    crowded = D.log_density(model, z, np.concatenate([easy, q]), method=m).numpy()[200:]
    # the grid is the same for every point: batching can only move a value by the float
    # rounding of a different matmul blocking, never by a solver step
    for v in (alone, chunk7, shuffled, crowded):
        assert np.abs(v - full).max() < 1e-10


def test_rk4_converges_to_the_exact_density(small):
    model, z, q, ref = small  # ref: exact trace at tol 1e-12
    errs = [
        np.abs(D.log_density(model, z, q, method=f"rk4:{n}").numpy() - ref).max()
        for n in (1, 2, 4, 8)
    ]
    assert all(b < a for a, b in zip(errs, errs[1:], strict=False)), errs
    assert errs[-1] < 1e-4 < errs[0]


def test_positions_without_the_trace_are_decodes(small):
    model, z, _, _ = small
    w = np.random.default_rng(1).standard_normal((50, 3))
    for method in ("rk4:3", "dopri5"):
        x, _ = D.decode(model, z, w, method=method, chunk=16)
        xp = D.decode_points(model, z, w, method=method, chunk=16)
        assert xp.shape == (50, 3)
        assert torch.allclose(x, xp, rtol=0, atol=1e-12), method
    assert D.decode_points(model, z, w[:0], method="rk4:3").shape == (0, 3)


@pytest.mark.parametrize("field", ["solver", "occupancy_solver"])
@pytest.mark.parametrize("value", ["rk4", "rk4:0", "bogus", "dopri5:3", "rk4:4:"])
def test_config_rejects_bad_solvers_in_one_line(field, value):
    with pytest.raises(ConfigError, match=f"prior.{field}") as e:
        load_config([], overrides=[f'prior.{field}="{value}"'])
    assert len(str(e.value).strip().splitlines()) == 1


@pytest.mark.parametrize("value", ["dopri5", "rk4:5", "euler:12", "heun3:6"])
def test_config_accepts_solvers(value):
    assert PriorConfig(solver=value, occupancy_solver=value).solver == value
