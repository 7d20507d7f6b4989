"""Target detection, issue 17's second part: the [detect] config section, the unseen half of a
one-sided view (plane of symmetry from free space), nose/tail by the prior's likelihood and
`process --refine-target`."""

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from pipeline_fakes import fake_detection, fake_gate
from target_fakes import shaped_detection

from hfrecon.cli import run
from hfrecon.config import DetectConfig, load_config
from hfrecon.geometry import rpy_matrix
from hfrecon.meshes import sample_surface
from hfrecon.prior.calibration import OccupancyCalibration
from hfrecon.prior.partial import RayVisibility
from hfrecon.target_detect.detector import Detector
from hfrecon.target_detect.height import censored_height, top_censored
from hfrecon.target_detect.nose_tail import apply, resolve, turned
from hfrecon.target_detect.refine import heading_deg, keep_nose, moved, search_circle
from hfrecon.target_detect.unseen import along_ridge, ridge_slope, ridge_y
from hfrecon.types import Mesh

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "sample_logs" / "tiny.mcap"
CI = ROOT / "pipelines" / "ci.toml"


def test_detect_section_sets_the_detector():
    cfg = load_config(overrides=["detect.margin=0.25", "detect.cluster_voxel=0.5"])
    det = Detector.from_config(cfg.detect)
    assert det.margin == 0.25 and det.cluster_voxel == 0.5
    assert Detector.from_config(DetectConfig()).seabed_threshold == 0.4
    with pytest.raises(Exception, match="detect"):
        load_config(overrides=["detect.no_such_key=1"])


def _scene(target_parts, track_y=10.0, altitude=4.0, seed=0):
    """World hits and their sensor origins of a side pass along x at y = track_y past boxes
    (centre, extents) standing on a seabed at z = 0, by exact ray casting."""
    move = trimesh.transformations.translation_matrix
    parts = [trimesh.creation.box(extents=e, transform=move(c)) for c, e in target_parts]
    target = trimesh.util.concatenate(parts)
    bed = trimesh.creation.box(extents=(40, 40, 0.1))
    bed.apply_translation((0, 0, -0.05))
    scene = trimesh.util.concatenate([target, bed])
    assert isinstance(target, trimesh.Trimesh) and isinstance(scene, trimesh.Trimesh)
    mesh = Mesh(np.asarray(scene.vertices, float), np.asarray(scene.faces, np.int64))
    rng = np.random.default_rng(seed)
    tm = Mesh(np.asarray(target.vertices, float), np.asarray(target.faces, np.int64))
    bed_pts = rng.uniform((-15, -15, 0), (15, 12, 0), (30000, 3))
    pts = np.concatenate([sample_surface(tm, 40000, rng)[0], bed_pts])
    views = np.c_[np.linspace(-12, 12, 25), np.full(25, track_y), np.full(25, altitude)]
    ray = RayVisibility(mesh)
    origin = np.full((len(pts), 3), np.nan)
    for v in views:
        seen = ray.visible(pts, v[None]) & np.isnan(origin[:, 0])
        origin[seen] = v
    keep = ~np.isnan(origin[:, 0])
    noise = rng.normal(0, 0.02, (int(keep.sum()), 3))
    return pts[keep] + noise, origin[keep]


def test_one_sided_view_box_holds_the_unseen_half():
    # an aircraft-like cross symmetric about y = 0, seen from the port side only
    # (a low wing: the fuselage hides the far wing from the track)
    parts = [((0, 0, 1.2), (10, 1.6, 2.0)), ((0.5, 0, 0.6), (3, 12, 0.2))]
    pts, org = _scene(parts, altitude=2.5)
    seen = pts[pts[:, 2] > 0.3]
    assert np.percentile(seen[:, 1], 5) > -1.0  # the starboard half is not seen
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    width = det.size[1]
    if abs(abs(det.rpy_deg[2]) - 90) < 45:  # heading across: the file's x is the wing
        width = det.size[0]
    assert 9.5 < width < 14.0, det  # both wings, not the seen one alone (about 6 m)
    assert abs(det.center[1]) < 1.2, det
    assert det.confidence["symmetry"] == 0.0  # a one-sided view: the plane is not trusted
    alone = Detector.from_config(DetectConfig(unseen_half=False))(pts, origins=org)
    assert alone.size[1] < 8.0 and alone.center[1] > 2.0  # what it was before: the seen half


def test_one_sided_view_plane_at_the_ridge():
    # fuselage, low wing and a fin at the tail, symmetric about y = 0, seen from the port side
    # at 4 m: the plane of symmetry at the ridge (the fuselage's top, the fin), held between
    # the seen middle and far edge; the box holds both wings about it
    parts = [((0, 0, 1.2), (10, 1.6, 2.0)), ((0.5, 0, 0.6), (3, 12, 0.2))]
    parts.append(((-4.5, 0, 2.8), (1.0, 0.2, 1.2)))
    pts, org = _scene(parts, altitude=4.0)
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    assert abs(abs(det.rpy_deg[2]) - 90) > 45, det  # heading along the fuselage
    assert abs(det.center[1]) < 0.4, det
    assert 11.0 < det.size[1] < 13.5, det
    local = np.c_[np.tile(np.linspace(0, 4, 40), 25), np.repeat(np.linspace(-2, 2, 25), 40)]
    flat = np.c_[local, np.zeros(len(local))]  # a flat top: no ridge
    assert ridge_y(flat) is None
    flat[:, 2] += np.where(np.abs(flat[:, 1] - 1.75) < 0.1, 1.0, 0.0)  # a rail stands higher
    for toward in (1.0, -1.0):  # the far side's quartile stays on the rail
        assert 1.6 <= (ridge_y(flat, toward) or 0.0) <= 1.9


def test_one_sided_view_heading_turned_onto_the_ridge_line():
    # the fuselage + low wing + fin side pass; a heading 6 deg off the fuselage is turned
    # onto it by the line of the ridge (the fuselage's top), a flat-topped box's is kept
    parts = [((0, 0, 1.2), (10, 1.6, 2.0)), ((0.5, 0, 0.6), (3, 12, 0.2))]
    parts.append(((-4.5, 0, 2.8), (1.0, 0.2, 1.2)))
    pts, org = _scene(parts, altitude=4.0)
    cl = pts[pts[:, 2] > 0.3]
    c0 = cl.mean(axis=0)
    for off in (-6.0, 6.0):
        yaw = along_ridge(cl, c0, math.radians(off), 0.0, org)
        assert abs(math.degrees(yaw)) < 1.0, (off, math.degrees(yaw))
    box_pts, box_org = _scene([((0, 0, 1.0), (8, 3, 2))])
    top = box_pts[box_pts[:, 2] > 0.3]
    yaw = along_ridge(top, top.mean(axis=0), math.radians(6.0), 0.0, box_org)
    assert yaw == pytest.approx(math.radians(6.0))  # a flat top has no ridge: kept
    x = np.linspace(-5, 5, 400)
    rail = np.c_[np.r_[x, x], np.r_[0.1 * x + 0.5, np.zeros(400)], np.r_[np.ones(400), 0 * x]]
    assert ridge_slope(rail) == pytest.approx(0.1, abs=0.02)  # the rail's line, not the floor
    assert ridge_slope(rail[:30]) is None  # too few points for a strip


def test_one_sided_view_of_a_box_seen_from_above_keeps_its_width():
    pts, org = _scene([((0, 0, 1.0), (8, 3, 2))])
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    assert 2.6 < det.size[1] < 4.2, det  # the top was seen across: not mirrored beyond it
    assert abs(det.center[1]) < 0.6, det


def test_turned_heading():
    for rpy in ((0, 0, 30), (8, 0, -40), (0, 3, 170)):
        R, T = rpy_matrix(rpy), rpy_matrix(turned(rpy))
        np.testing.assert_allclose(T[:, 0], -R[:, 0], atol=1e-6)
        np.testing.assert_allclose(T[:, 1], -R[:, 1], atol=1e-6)
        np.testing.assert_allclose(T[:, 2], R[:, 2], atol=1e-6)


class HeadingPrior:
    """A prior that explains the points `good` nats/point above its level when the frame's x
    axis points along +x world, `bad` otherwise."""

    def __init__(self, good, bad):
        self.good, self.bad = good, bad

    def encode(self, points, target):
        return np.array([float(target.T_world_target[0, 0])])

    def calibration(self, latent):
        return OccupancyCalibration(level=0.0, width=1.0, mass=0.9), np.zeros((16, 3))

    def log_scale(self, target):
        return 0.0

    def log_density(self, latent, points, target):
        return np.full(len(points), self.good if latent[0] > 0 else self.bad)


def test_nose_tail_by_the_likelihood_of_both_headings():
    prior = HeadingPrior(good=1.5, bad=0.2)
    # the likelihood and the taper (fin at the tail end) agree: resolved
    kept = resolve(shaped_detection(10.0, "-x"), prior, fake_gate(), margin=0.2)
    assert kept.verdict == "resolved" and not kept.flipped and kept.confidence > 0.9
    flipped = resolve(shaped_detection(170.0, "+x"), prior, fake_gate(), margin=0.2)
    assert flipped.verdict == "resolved" and flipped.flipped and "agree" in flipped.reason
    det = apply(fake_detection(170.0), flipped)
    assert heading_deg(det.rpy_deg, (0, 0, 0)) < 11.0 and det.nose_tail == "resolved"
    assert det.symmetry_normal_world == (0, -1, 0)
    # too small a difference, or a prior that does not apply: ambiguous, heading unchanged
    close = resolve(shaped_detection(10.0, "-x"), HeadingPrior(1.5, 1.4), fake_gate(), margin=0.2)
    assert close.verdict == "ambiguous"
    out = resolve(shaped_detection(10.0, "-x"), prior, fake_gate(zero=2.0, full=3.0), margin=0.2)
    assert out.verdict == "ambiguous" and "does not explain" in out.reason
    assert apply(fake_detection(10.0), out).rpy_deg == (0.0, 0.0, 10.0)


def test_nose_tail_needs_the_taper_to_agree():
    prior = HeadingPrior(good=1.5, bad=0.2)  # the likelihood prefers the detected heading
    # the taper says the other way (the fin at +x): ambiguous; the prior is in under the
    # detected heading only (weights 1 / 0.2), so that heading is kept
    nt = resolve(shaped_detection(10.0, "+x"), prior, fake_gate(), margin=0.2)
    assert nt.verdict == "ambiguous" and not nt.flipped and "disagree" in nt.reason
    assert nt.cue < -0.05 and nt.confidence == 0.0
    # no taper (a flat top): ambiguous too, the prior's better heading kept
    nt = resolve(shaped_detection(10.0), prior, fake_gate(), margin=0.2)
    assert nt.verdict == "ambiguous" and not nt.flipped and "unclear" in nt.reason
    # a stricter taper margin than the fin's: ambiguous
    nt = resolve(shaped_detection(10.0, "-x"), prior, fake_gate(), margin=0.2, cue_margin=0.5)
    assert nt.verdict == "ambiguous"
    # the prior used under both headings alike (weights 1 / 1): the taper's heading
    both = HeadingPrior(good=1.5, bad=1.4)
    nt = resolve(shaped_detection(10.0, "+x"), both, fake_gate(), margin=0.2)
    assert nt.verdict == "ambiguous" and nt.flipped and "the taper's" in nt.reason


def test_refine_helpers():
    (x, y), r = search_circle((3.0, -2.0, 1.0), (8.0, 6.0, 2.0), 5.0)
    assert (x, y) == (3.0, -2.0) and r == pytest.approx(10.0)
    back = keep_nose(fake_detection(175.0), (0.0, 0.0, 0.0))
    assert heading_deg(back.rpy_deg, (0, 0, 0)) == pytest.approx(5.0, abs=1e-3)
    m = moved({"center": [0, 0, 1], "rpy_deg": [0, 0, 0], "size": [10, 10, 2]}, fake_detection(4.0))
    assert m["centre_m"] == 0.0 and m["heading_deg"] == pytest.approx(4.0, abs=1e-3)
    assert m["size_pct"] == [0.0, -20.0, 50.0]
    assert math.isclose(heading_deg((0, 0, 90), (0, 0, -90)), 180.0)


def test_process_refine_target(tmp_path, capsys):
    log = tmp_path / "tiny.mcap"
    shutil.copy(TINY, log)
    shutil.copy(TINY.with_suffix(".target.toml"), log.with_suffix(".target.toml"))
    args = ["process", str(log), "-p", str(CI), "--no-rerun", "--no-mcap", "--refine-target"]
    assert run([*args, "--out", str(tmp_path / "r")]) == 0
    out = capsys.readouterr().out
    assert "refined in the log's" in out and "moved" in out and "prior gate" in out
    summary = json.loads((tmp_path / "r" / "tiny.summary.json").read_text())
    det = summary["target"]["detected"]
    assert summary["target"]["file"].endswith("tiny.target.toml")
    given = load_config([TINY.with_suffix(".target.toml")], []).target
    assert given.center is not None
    assert det["refined_from"]["center"] == list(given.center)
    assert det["moved"]["centre_m"] < 2.5 and det["moved"]["heading_deg"] <= 90.0
    assert summary["config"]["target"]["center"] == det["center"]  # the run used the refined box


# a side pass at the sensor's altitude never sees the target's top (the highest beam stops
# below it); the box's height then comes from the length, not the seen top
def _below_top_beam(pts, org, top_beam_deg):
    """Only what a sonar whose highest beam points `top_beam_deg` (below level) sees."""
    v = pts - org
    el = np.degrees(np.arctan2(v[:, 2], np.hypot(v[:, 0], v[:, 1])))
    keep = el <= top_beam_deg
    return pts[keep], org[keep]


def test_a_top_above_the_highest_beam_takes_its_height_from_the_length():
    # a 12 m long, 4 m high hull seen from 2.5 m up with the beams no higher than -2 deg:
    # nothing above ~2.2 m is seen
    pts, org = _below_top_beam(*_scene([((0, 0, 2.0), (12, 3, 4.0))], altitude=2.5), -2.0)
    seen = pts[pts[:, 2] > 0.3]
    assert seen[:, 2].max() < 2.6
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    assert det.confidence["top_seen"] == 0.0
    assert 3.3 < det.size[2] < 4.6, det  # 0.33 x ~12 m, not the seen ~2.3 m
    off = Detector.from_config(DetectConfig(censored_height_ratio=0.0))(pts, origins=org)
    assert off.size[2] < 2.8 and off.confidence["top_seen"] == 1.0  # the seen top, as before
    assert det.center[2] > off.center[2] + 0.5  # the box grows upwards from the seabed


def test_a_top_below_the_highest_beam_keeps_its_seen_height():
    # a low 1.2 m box seen from 4 m up with beams up to level: its top is seen
    pts, org = _below_top_beam(*_scene([((0, 0, 0.6), (10, 3, 1.2))], altitude=4.0), 0.0)
    det = Detector.from_config(DetectConfig())(pts, origins=org)
    assert det.confidence["top_seen"] == 1.0
    assert 1.0 < det.size[2] < 1.6, det


def test_censoring_helpers():
    org = np.zeros((4, 3))
    all_pts = np.array([[10.0, 0, 0], [20.0, 0, 0], [10.0, 0, -1], [5.0, 0, -2]])
    near_ceiling = np.array([[10.0, 0, -0.1], [10.0, 0, -3]])
    assert top_censored(near_ceiling, org[:2], all_pts, org, band=0.3, share=0.5)
    assert not top_censored(near_ceiling, org[:2], all_pts, org, band=0.3, share=0.6)
    assert censored_height(2.0, 12.0, ratio=0.33) == 0.33 * 12.0
    assert censored_height(5.0, 12.0, ratio=0.33) == 5.0
