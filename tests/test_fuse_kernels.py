"""hfrecon.fuse_kernels: the counts rules in one numba pass give `fusion.fuse`'s numpy bits, for
the default and its variants, on fresh grids and across calls that reuse the memo."""

import numpy as np
import pytest

from hfrecon import fuse_kernels, fusion
from hfrecon.config import load_config

SHAPE = (23, 19, 17)


def _numpy_uses_libm() -> bool:
    """Whether numpy's float64 exp, log and pow give the C library's bits here, as numba's do
    (no AVX-512: numpy's own SIMD float64 exp/log/pow run only there, and may differ by an ulp)."""
    import math

    x = np.random.default_rng(0).uniform(-30.0, 30.0, 20000)
    y = np.abs(x) + 1e-3
    exp_ok = np.exp(x).tolist() == [math.exp(v) for v in x.tolist()]
    log_ok = np.log(y).tolist() == [math.log(v) for v in y.tolist()]
    return exp_ok and log_ok and (y**0.97).tolist() == [math.pow(v, 0.97) for v in y.tolist()]


LIBM = _numpy_uses_libm()


def _same(got: np.ndarray, ref: np.ndarray, what=None) -> None:
    """The numpy path's bits where numpy's exp/log are the C library's (this project's machines);
    elsewhere within an ulp or two of float32 (the run's output is then this kernel's)."""
    assert got.dtype == ref.dtype and got.shape == ref.shape, what
    if LIBM:
        assert got.tobytes() == ref.tobytes(), what
    else:
        np.testing.assert_array_max_ulp(got, ref, maxulp=2)


def _grids(seed: int) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """Expert grids like a run's: many cells exactly unknown (0.5), without hits (0) or passes
    (free 1), repeated values, a P_g that underflows in places."""
    rng = np.random.default_rng(seed)

    def probs(unknown: float, fill: float) -> np.ndarray:
        p = rng.random(SHAPE).astype(np.float32)
        p[rng.random(SHAPE) < unknown] = fill
        return p

    g = probs(0.1, 0.0) ** 4
    g[rng.random(SHAPE) < 0.05] = 1.0
    grids = {"hilbert": probs(0.6, 0.5), "prior": g.astype(np.float32),
             "mirror": probs(0.5, 0.5), "counts": probs(0.8, 0.0)}  # fmt: skip
    free = probs(0.5, 1.0)
    mask = np.zeros(SHAPE, bool)
    mask[3:20, 2:17, 1:15] = rng.random((17, 15, 14)) < 0.9
    return grids, mask, free


def _numpy_fuse(monkeypatch, *args, **kw) -> np.ndarray:
    with monkeypatch.context() as m:
        m.setattr(fuse_kernels, "fuse", lambda *a, **k: None)
        return fusion.fuse(*args, **kw)


CONFIGS = [
    [],  # the default: Calibrated(SpatialRule(PriorWeightedFloor)), tempered, occupied
    ["fusion.free_pass_temper_occupied=false"],
    ["fusion.free_pass_temper=1.0"],
    ["fusion.free_pass_cells=0"],  # no tally
    ["fusion.count_floor_unexplained=0.5", "fusion.mirror_weight_unseen_unexplained=8"],
    ["fusion.mirror_weight_unseen=1", "fusion.mirror_weight_unseen_unexplained=1"],
    ["fusion.hilbert_weight=1", "fusion.mirror_weight=2.5"],
    ["fusion.mirror_weight_unseen_nohit_unexplained=1.0"],  # counts_x_fused_nohit below weight 1
    ["fusion.mirror_weight_unseen_nohit_unexplained=2.5", "fusion.mirror_weight_unseen=1"],
    ["fusion.mirror_nohit_sheet=false"],  # the default: the hit sheet on (weight 0)
    [
        "fusion.count_floor=0",
        "fusion.count_floor_unexplained=0",
        "fusion.free_pass_cells=0",
        "fusion.mirror_weight_unseen=1",
        "fusion.mirror_weight_unseen_unexplained=1",
        "fusion.tie_break_cells=0",
        "fusion.hilbert_weight=1",
    ],  # fmt: skip
]
EXPERT_SETS = [
    ["hilbert", "prior", "mirror", "counts"],
    ["mirror", "counts", "hilbert"],
    ["prior", "counts"],
    ["counts"],
    ["hilbert", "prior", "mirror"],
    ["prior"],
]


@pytest.mark.parametrize("overrides", CONFIGS)
@pytest.mark.parametrize("weight", [1.0, 0.6690386366057177, 0.5, 0.0])
def test_the_kernel_gives_numpys_bits(monkeypatch, overrides, weight):
    rule = fusion.rule_from_config(load_config(overrides=overrides).fusion)
    grids, mask, free = _grids(len(overrides))
    for experts in EXPERT_SETS:
        sheeted = fusion.sheeted(grids, mask, rule, experts, weight)  # fuse's first step
        kernel = fuse_kernels.fuse(sheeted, mask, rule, experts, weight, free)
        ref = _numpy_fuse(monkeypatch, grids, mask, rule, experts, prior_weight=weight, free=free)
        if experts == ["prior"] and weight == 0.0:  # no expert left: the Hilbert map, numpy's
            assert kernel is None
            continue
        assert kernel is not None, "the counts rules are the kernel's"
        _same(kernel, ref, (overrides, weight, experts))
        _same(fusion.fuse(grids, mask, rule, experts, prior_weight=weight, free=free), ref)


def test_the_memo_reuses_only_what_did_not_change(monkeypatch):
    """Calls on one mask as output frames make them: some cells change, the prior's weight
    moves, a grid changes shape: each result is the numpy path's on the same inputs."""
    rule = fusion.rule_from_config(load_config().fusion)
    experts = ["hilbert", "prior", "mirror", "counts"]
    grids, mask, free = _grids(7)
    rng = np.random.default_rng(1)
    for step, weight in enumerate([1.0, 1.0, 0.8, 0.8, 0.8, 1.0]):
        if step in (1, 3):
            for name in ("hilbert", "counts", "mirror"):
                some = rng.random(SHAPE) < 0.1
                grids[name] = np.where(some, rng.random(SHAPE), grids[name]).astype(np.float32)
            free = np.where(rng.random(SHAPE) < 0.1, np.float32(0.3), free).astype(np.float32)
        if step == 4:
            grids["prior"] = (grids["prior"] * np.float32(0.9)).astype(np.float32)
        got = fusion.fuse(grids, mask, rule, experts, prior_weight=weight, free=free)
        ref = _numpy_fuse(monkeypatch, grids, mask, rule, experts, prior_weight=weight, free=free)
        _same(got, ref, step)
    assert id(mask) in fuse_kernels._MEMOS
    other = mask.copy()  # another mask (a grown workspace's): its own memo
    got = fusion.fuse(grids, other, rule, experts, prior_weight=1.0, free=free)
    _same(got, _numpy_fuse(monkeypatch, grids, other, rule, experts, prior_weight=1.0, free=free))
    key = id(other)
    assert key in fuse_kernels._MEMOS
    del other  # its memo goes with it
    assert key not in fuse_kernels._MEMOS


def test_what_the_kernel_leaves_to_numpy():
    grids, mask, free = _grids(3)
    experts = ["hilbert", "prior", "mirror", "counts"]
    for overrides in (["fusion.rule=poe_x_prior"], ["fusion.expert_blur_cells=1"],
                      ["fusion.mirror_weight_reach=2"]):  # fmt: skip
        rule = fusion.rule_from_config(load_config(overrides=overrides).fusion)
        assert fuse_kernels.fuse(grids, mask, rule, experts, 1.0, free) is None, overrides
    rule = fusion.rule_from_config(load_config().fusion)
    as64 = dict(grids, counts=grids["counts"].astype(np.float64))
    assert fuse_kernels.fuse(as64, mask, rule, experts, 1.0, free) is None
    assert fuse_kernels.fuse(grids, mask.astype(np.uint8), rule, experts, 1.0, free) is None
