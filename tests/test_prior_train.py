"""Shape-prior training: dataset builder, partial views, metrics, flow-matching loop, weights."""

from __future__ import annotations

from typing import cast

import numpy as np
import pytest
import torch
import trimesh

from hfrecon.prior import partial
from hfrecon.prior.dataset import (
    Normalisation,
    ShapeSet,
    build_dataset,
    folder_split,
    sample_surface,
)
from hfrecon.prior.metrics import (
    chamfer,
    choose_bandwidth,
    completion_scores,
    fscore,
    kde_log_density,
)
from hfrecon.types import Mesh


def _plane_mesh(span: float, seed: int) -> trimesh.Trimesh:
    """A toy aircraft: a long fuselage box, a wide thin wing box and a tail fin."""
    rng = np.random.default_rng(seed)
    fus = trimesh.creation.box((4.0, 0.5, 0.5))
    wing = trimesh.creation.box((0.8, span, 0.08))
    fin = trimesh.creation.box((0.5, 0.06, 0.7 + 0.2 * rng.random()))
    fin.apply_translation((-1.7, 0.0, 0.5))
    return cast(trimesh.Trimesh, trimesh.util.concatenate([fus, wing, fin]))


@pytest.fixture(scope="module")
def mesh_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    for i in range(4):
        _plane_mesh(2.5 + 0.5 * i, i).export(folder / f"plane{i}.obj")
    return folder


def test_sample_surface_is_area_weighted():
    # two triangles of areas 0.5 and 1.5 (z = 0 and z = 1): a quarter of the samples on the first
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [3, 0, 1], [0, 1, 1]], float)
    mesh = Mesh(v, np.array([[0, 1, 2], [3, 4, 5]]))
    x = sample_surface(mesh, 40000, np.random.default_rng(0))
    assert np.all((x[:, 2] == 0) | (x[:, 2] == 1))
    assert abs((x[:, 2] == 0).mean() - 0.25) < 0.01
    first = x[x[:, 2] == 0]
    assert np.all(first[:, 0] + first[:, 1] <= 1 + 1e-12) and np.all(first >= 0)


def test_dataset_builder_on_mesh_folder(mesh_folder, tmp_path):
    paths = folder_split(mesh_folder, val_every=4)
    assert [p.name for p in paths["val"]] == ["plane3.obj"] and len(paths["train"]) == 3
    sets = build_dataset(paths, tmp_path, n_points=512, n_views=3, seed=1)
    tr = sets["train"]
    assert tr.points.shape == (3, 512, 3) and tr.views.shape == (3, 3, 512)
    # unit length: the x extent of every shape is 1 and the bbox is centred
    ext = tr.points.max(1) - tr.points.min(1)
    np.testing.assert_allclose(ext[:, 0], 1.0, atol=0.02)
    np.testing.assert_allclose(0.5 * (tr.points.max(1) + tr.points.min(1))[:, 0], 0, atol=0.02)
    # the second call reads the cache: identical arrays, no new file
    files = sorted(tmp_path.iterdir())
    again = build_dataset(paths, tmp_path, n_points=512, n_views=3, seed=1)
    assert sorted(tmp_path.iterdir()) == files and len(files) == 1
    np.testing.assert_array_equal(again["train"].points, tr.points)
    np.testing.assert_array_equal(again["val"].views, sets["val"].views)
    # a view sees part of the shape, never all of it (the underside is hidden from above)
    share = tr.views.mean(2)
    assert np.all(share > 0.05) and np.all(share < 0.9)


def test_normalisation_round_trip():
    pts = np.random.default_rng(0).normal(size=(2, 100, 3)) * [1, 2, 3] + [1, 0, -1]
    norm = Normalisation.fit(pts)
    x = norm.to_model(pts)
    np.testing.assert_allclose(x.reshape(-1, 3).mean(0), 0, atol=1e-12)
    assert abs(x.std() - 1) < 1e-12
    np.testing.assert_allclose(norm.to_unit(x), pts, atol=1e-12)
    again = Normalisation.from_dict(norm.as_dict())
    np.testing.assert_allclose(again.to_model(pts), x)


def _sphere():
    s = trimesh.creation.icosphere(subdivisions=4, radius=0.3)
    return Mesh(np.asarray(s.vertices), np.asarray(s.faces))


def test_ray_visibility_on_a_sphere_is_the_front_half():
    mesh = _sphere()
    x = sample_surface(mesh, 4000, np.random.default_rng(0))
    seen = partial.RayVisibility(mesh).visible(x, np.array([[100.0, 0, 0]]))
    normal = x / np.linalg.norm(x, axis=1, keepdims=True)
    front = normal[:, 0] > 0.05
    back = normal[:, 0] < -0.05
    assert seen[front].all() and not seen[back].any()


def test_hpr_and_side_pass_see_the_port_side():
    mesh = _sphere()
    x = sample_surface(mesh, 3000, np.random.default_rng(1))
    vp = partial.side_pass_viewpoints()
    assert np.all(vp[:, 1] == 0.6) and np.all(vp[:, 2] == 0.15)
    ray = partial.RayVisibility(mesh).visible(x, vp)
    hpr = partial.visible_hpr(x, vp)
    assert (ray == hpr).mean() > 0.95
    # convex: seen exactly where the surface faces a viewpoint (the band allows for facets)
    normal = x / np.linalg.norm(x, axis=1, keepdims=True)
    to_v = vp[None] - x[:, None]
    facing = np.max(
        np.einsum("nd,nkd->nk", normal, to_v / np.linalg.norm(to_v, axis=2)[..., None]), 1
    )
    assert ray[facing > 0.06].all() and not ray[facing < -0.06].any()
    assert (x[ray, 1] > 0).mean() > 0.65 and ray[np.argmax(x[:, 1])]
    assert ray[np.argmax(x[:, 1])] and not ray[np.argmin(x[:, 1])]


def test_mirror_y():
    p = np.array([[1.0, 2.0, 3.0], [-1.0, -0.5, 0.0]])
    np.testing.assert_array_equal(partial.mirror_y(p), [[1, -2, 3], [-1, 0.5, 0]])


def test_metric_exact_answers():
    pred = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    truth = np.array([[0.0, 0, 0]])
    assert chamfer(pred, truth) == pytest.approx(0.5)
    assert chamfer(truth, truth) == 0.0
    s = fscore(pred, truth, 0.5)
    assert s == {"precision": 0.5, "recall": 1.0, "f": pytest.approx(2 / 3)}
    assert fscore(pred + 10, truth, 0.5)["f"] == 0.0
    box = np.array([[0.0, 0, 0], [3.0, 4, 0]])  # diagonal 5: thresholds 0.05 and 0.1
    c = completion_scores(box + [[0.07, 0, 0], [0, 0, 0]], box)
    assert c["precision@0.01"] == 0.5 and c["precision@0.02"] == 1.0


def test_kde_exact_and_bandwidth_choice():
    h = 0.2
    lp = kde_log_density(np.zeros((1, 3)), np.array([[0.0, 0, 0], [h, 0, 0]]), h)
    np.testing.assert_allclose(
        lp, [-1.5 * np.log(2 * np.pi * h * h), -1.5 * np.log(2 * np.pi * h * h) - 0.5]
    )
    rng = np.random.default_rng(0)
    pairs = [(rng.normal(0, 0.3, (400, 3)), rng.normal(0, 0.3, (200, 3))) for _ in range(2)]
    best, scores = choose_bandwidth(pairs, [0.01, 0.1, 1.0])
    assert best == 0.1 and set(scores) == {0.01, 0.1, 1.0}


# --- training -------------------------------------------------------------------------------


def _tiny():
    from hfrecon.prior.recipe import PriorRecipe

    rng = np.random.default_rng(0)
    pts = rng.normal(0, 0.2, (4, 64, 3)).astype(np.float32) * [1, 0.6, 0.2]
    views = rng.random((4, 3, 64)) < 0.5
    data = ShapeSet(pts.astype(np.float32), views, [f"s{i}" for i in range(4)])
    recipe = PriorRecipe.model_validate(
        {
            "model": {"zdim": 8, "dims": [16, 16]},
            "train": {
                "steps": 4,
                "batch_shapes": 2,
                "points": 32,
                "encoder_points": 16,
                "warmup": 1,
                "checkpoint_every": 2,
            },
        }
    )
    return recipe, data, Normalisation.fit(pts)


def test_fast_velocity_matches_the_model():
    from hfrecon.prior.train import build_model, fast_velocity

    recipe, _, _ = _tiny()
    model = build_model(recipe.model, 0)
    x, z = torch.randn(3, 5, 3), torch.randn(3, 8)
    t = torch.tensor([0.1, 0.5, 0.9])
    ours = fast_velocity(model, t[:, None].expand(3, 5), x, z)
    ref = torch.stack(
        [model.velocity(float(t[b]), x[b : b + 1], z[b : b + 1])[0] for b in range(3)]
    )
    torch.testing.assert_close(ours, ref, atol=1e-6, rtol=1e-5)


def test_resume_equals_uninterrupted(tmp_path):
    from hfrecon.prior.train import train

    recipe, data, norm = _tiny()
    recipe.train.out_dir = str(tmp_path / "a")
    full, losses_full = train(recipe, data, norm)
    recipe.train.out_dir = str(tmp_path / "b")
    train(recipe, data, norm, stop_after=2)
    resumed, losses = train(recipe, data, norm, resume=True)
    assert len(losses) == 4 and np.all(np.isfinite(losses))
    assert losses == losses_full
    for k, v in full.state_dict().items():
        assert torch.equal(v, resumed.state_dict()[k]), k


def test_exported_weights_load_safely(tmp_path):
    from hfrecon.prior.checkpoint import save_prior_weights
    from hfrecon.prior.pointflow import PointFlowModel
    from hfrecon.prior.train import train

    recipe, data, norm = _tiny()
    recipe.train.out_dir = str(tmp_path)
    model, _ = train(recipe, data, norm, stop_after=1)
    path = tmp_path / "w.pt"
    save_prior_weights(path, model, norm.as_dict(), card={"note": "test"})
    blob = torch.load(path, weights_only=True)
    assert blob["format"] == "hfrecon-prior/1" and blob["card"] == {"note": "test"}
    assert blob["normalisation"]["std"] == pytest.approx(norm.std)
    again = PointFlowModel(**blob["model"])
    again.load_state_dict(blob["state_dict"], strict=True)
    assert not again.config()["batch_norm"]


def test_cli_train_and_complete(mesh_folder, tmp_path):
    from hfrecon.cli import run

    recipe = tmp_path / "r.toml"
    recipe.write_text(
        f'[data]\nmesh_folder = "{mesh_folder}"\npoints_per_shape = 256\nviews_per_shape = 2\n'
        f'cache_dir = "{tmp_path / "cache"}"\n'
        "[model]\nzdim = 8\ndims = [16]\n"
        f"[train]\nsteps = 2\nbatch_shapes = 2\npoints = 32\nencoder_points = 16\nwarmup = 1\n"
        f'out_dir = "{tmp_path / "run"}"\nweights_out = "{tmp_path / "w.pt"}"\n'
    )
    assert run(["prior", "train", "--pipeline", str(recipe)]) == 0
    assert (tmp_path / "w.pt").is_file() and (tmp_path / "run" / "loss.png").is_file()
    cloud = tmp_path / "half.npy"
    pts = np.random.default_rng(0).normal(0, 1, (300, 3)) * [2, 1, 0.3]
    np.save(cloud, pts[pts[:, 1] > 0])
    out = tmp_path / "done.npy"
    code = run(
        [
            "prior",
            "complete",
            str(cloud),
            "--weights",
            str(tmp_path / "w.pt"),
            "--out",
            str(out),
            "--truth",
            str(cloud),
            "-n",
            "64",
        ]
    )
    assert code == 0
    done = np.load(out)
    assert done.shape == (64, 3) and np.all(np.isfinite(done))
    assert out.with_suffix(".png").is_file()
    assert (
        run(
            [
                "prior",
                "complete",
                str(tmp_path / "missing.npy"),
                "--weights",
                str(tmp_path / "w.pt"),
            ]
        )
        == 1
    )
