"""FLS free space for beams without a return, and the front end's counts (issue 19).

A beam that detects nothing up to the image's last range bin is free space across its aperture
(`[sonar] free_no_return`): `arc_samples` free-only rays, weights 1 / arc_samples, like the rays
in front of a return's arc samples. The counts reach summary.json and process's table."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap_factory import Ros2LogWriter
from sgd_preset import sgd_hilbert
from test_fls import STORE, TYPE, encode, fan, front_end, synthetic_ping
from test_fls_pipeline import CI, WEIGHTS, dive  # noqa: F401  (the module fixture)

from hfrecon.cli import run
from hfrecon.config import HilbertConfig
from hfrecon.fls_mapping import crop_free
from hfrecon.io.mcap_source import FrameSource
from hfrecon.mapping.hilbert import HilbertMap
from hfrecon.sim.writer import IMAGE_TOPIC
from hfrecon.types import Frame, FreeRays


def test_beams_without_a_return_become_free_rays_across_the_aperture():
    img, first, _ = synthetic_ping()
    fe = front_end(free_no_return=True, arc_samples=6, elevation_aperture_deg=20.0)
    arcs = fe.arcs(img)
    silent = np.nonzero(np.isnan(first))[0]  # beams that see nothing
    assert arcs.free is not None and len(silent) > 0
    ends, w = arcs.free.ends, arcs.free.weights
    assert ends.shape == (6 * len(silent), 3)
    np.testing.assert_allclose(w, 1 / 6)
    np.testing.assert_allclose(np.linalg.norm(ends, axis=1), img.ranges[-1])  # max range
    # azimuth: those of the silent beams; elevation: stratified across +-10 deg
    az = np.degrees(np.arctan2(ends[:, 1], ends[:, 0])).reshape(len(silent), 6)
    want = np.degrees(np.arctan2(fan(24)[silent, 1], fan(24)[silent, 0]))
    np.testing.assert_allclose(az, np.repeat(want[:, None], 6, 1), atol=1e-9)
    el = np.degrees(np.arcsin(ends[:, 2] / img.ranges[-1])).reshape(len(silent), 6)
    np.testing.assert_allclose(el[0], (np.arange(6) + 0.5) / 6 * 20 - 10, atol=1e-9)
    st = fe.stats
    assert st.no_return_beams == len(silent) and st.free_rays == 6 * len(silent)
    assert st.returns == len(arcs.points) // 6


def test_free_rays_are_off_unless_asked_for():
    img, _, _ = synthetic_ping()
    fe = front_end()
    assert fe.arcs(img).free is None and fe.stats.free_rays == 0
    assert fe.stats.no_return_beams > 0  # counted either way


def test_the_counts_see_ghosts_near_field_and_weak_later_returns():
    img, first, second = synthetic_ping()
    fe = front_end(max_returns=3)
    fe.arcs(img)
    rec = fe.stats.record()
    assert rec["pings"] == 1 and rec["empty_pings"] == 0
    assert rec["ghosts"] > 0  # the 2r copies
    assert rec["near_field_beams"] == 24  # ringing in every beam, blanked
    assert rec["returns"] >= np.isfinite(first).sum() + len(second)
    assert rec["apertures_deg"] == [20.0]
    json.dumps(rec)  # summary.json can hold it


def test_a_noise_only_ping_is_empty_and_all_free():
    rng = np.random.default_rng(3)
    px = np.clip(rng.exponential(20.0, (300, 16)), 0, 255).astype(np.uint8)
    from hfrecon.io.sonar_image import SonarImage

    img = SonarImage(0, "sonar", fan(16), 1.0 + 0.05 * np.arange(300), px, 0, np.zeros(0),
                     np.zeros(0))  # fmt: skip
    fe = front_end(free_no_return=True)
    arcs = fe.arcs(img)
    assert len(arcs.points) == 0 and arcs.free is not None and len(arcs.free.ends) == 16 * 8
    assert fe.stats.empty_pings == 1


def _log(path, pings: int, silent_every: int):
    """Pings of 8 beams with a return at 6 m, and every `silent_every`-th one without any."""
    px = np.zeros((200, 8), np.uint8)
    px[100:104] = 250
    blank = np.zeros_like(px)
    ranges = 1.0 + 0.05 * np.arange(200)
    schema = STORE.generate_msgdef(TYPE, ros_version=2)[0].encode()
    with Ros2LogWriter(path) as w:
        w.write_tf(0, [("base_link", "sonar", np.eye(4))], static=True)
        for i in range(pings):
            stamp = 10**9 + i * 10**8
            w.write_tf(stamp - 10**7, [("map", "base_link", np.eye(4))])
            w.write_tf(stamp + 10**7, [("map", "base_link", np.eye(4))])
            img = blank if i % silent_every == silent_every - 1 else px
            buf = encode(img, code=0, directions=fan(8), ranges=ranges, stamp_ns=stamp)
            w.write_raw("/oculus/image", TYPE, buf, stamp, schema_data=schema)
    return path


def test_an_empty_ping_with_free_rays_is_a_frame(tmp_path):
    path = _log(tmp_path / "e.mcap", 6, 3)
    plain = FrameSource(path)
    assert len(list(plain)) == 4 and plain.stats.empty_clouds == 2  # as before: skipped
    from hfrecon.config import SonarConfig

    src = FrameSource(path, sonar=SonarConfig(free_no_return=True))
    frames = list(src)
    assert len(frames) == 6 and src.stats.empty_clouds == 0
    empty = [f for f in frames if len(f.points) == 0]
    assert len(empty) == 2 and all(f.free is not None and len(f.free.ends) == 64 for f in empty)
    assert all(f.free is not None and len(f.free.ends) == 0 for f in frames if len(f.points))


def _frame(ends, T=None) -> Frame:
    ends = np.asarray(ends, float)
    return Frame(0, np.eye(4) if T is None else T, np.zeros((0, 3)), None,
                 FreeRays(ends, np.full(len(ends), 0.5)))  # fmt: skip


def test_free_rays_are_cropped_to_max_range_and_the_workspace():
    lo, hi = np.array([-1.0, -5.0, -5.0]), np.array([8.0, 5.0, 5.0])
    T = np.eye(4)
    T[:3, 3] = (-2.0, 0.0, 0.0)  # the sensor 1 m outside the box's lower x face
    f = _frame([[30.0, 0, 0], [0, 30.0, 0], [0.2, 0, 0], [-30.0, 0, 0]], T)
    out = crop_free(f, 0.5, 20.0, (lo, hi))
    assert out is not None and len(out.ends) == 1  # the other rays miss the box or are short
    np.testing.assert_allclose(out.ends[0], [8.0, 0.0, 0.0])  # where the ray leaves the box
    assert out.starts is not None
    np.testing.assert_allclose(out.starts, [1.0])  # where it enters, from the sensor
    out = crop_free(f, 0.5, 5.0, (lo, hi))  # max range inside the box: shortened, not dropped
    assert out is not None
    np.testing.assert_allclose(out.ends[0], [3.0, 0.0, 0.0])
    np.testing.assert_allclose(out.weights, [0.5])
    assert crop_free(_frame([[0, 30.0, 0]], T), 0.5, 20.0, (lo, hi)) is None


def _map(**kw) -> HilbertMap:
    return HilbertMap.from_config(HilbertConfig(**kw), seed=1)


def test_free_rays_carve_free_space_without_a_hit():
    """The whole ray (from its start, no margin, no window) is free; nothing is a hit."""
    hm = _map(free_per_metre=10.0)
    ends = np.array([[10.0, y, 0.0] for y in np.linspace(-1, 1, 9)])
    free = FreeRays(ends, np.full(9, 0.125), np.full(9, 2.0))
    for _ in range(5):
        st = hm.update(np.zeros(3), np.zeros((0, 3)), free=free)
        assert st.hits == 0 and st.free > 0
    p = hm.query(np.stack([np.linspace(2.5, 9.8, 15), np.zeros(15), np.zeros(15)], 1))
    assert np.all(p < 0.5), p  # free up to the end: not only the window before a hit's margin
    assert hm.query(np.array([[0.5, 0.0, 0.0]]))[0] == 0.5  # before the start: not learned


@pytest.mark.parametrize("sgd", [True, False], ids=["sgd", "default"])
def test_no_free_rays_is_the_dataset_of_before(sgd):
    """The SGD map (pipelines/sgd.toml: no hit gate, so no step weights) and the default (the
    peak hit-support gate weighs the hits): no free rays, the same dataset; a free ray's
    samples come after the hits' at its weight, the hits' weights unchanged."""
    hm = HilbertMap.from_config(sgd_hilbert(), seed=1) if sgd else _map()
    pts = np.array([[5.0, 0.0, 0.0], [6.0, 1.0, 0.0]])
    X0, y0, s0 = hm.weighted_dataset(np.zeros(3), pts, 0, None)
    X1, y1, s1 = hm.weighted_dataset(np.zeros(3), pts, 0, None, None)
    assert X0.tobytes() == X1.tobytes() and y0.tobytes() == y1.tobytes()
    if sgd:
        assert s0 is s1 is None
    else:
        assert s0 is not None and s1 is not None and np.array_equal(s0, s1)
    X2, y2, s2 = hm.weighted_dataset(
        np.zeros(3), pts, 0, None, FreeRays(np.array([[0.0, 8.0, 0.0]]), np.array([0.25]))
    )
    n = len(X0)  # the hits' samples first, unchanged; the free ray's after, at its weight
    assert X2[:n].tobytes() == X0.tobytes() and np.all(y2[n:] == 0) and len(X2) > n
    assert s2 is not None and np.all(s2[:n] == (1 if s0 is None else s0))
    assert np.all(s2[n:] == 0.25)


def test_bad_free_rays_are_one_line_errors():
    from hfrecon.errors import InputError

    hm = _map()
    with pytest.raises(InputError, match="weights"):
        hm.update(np.zeros(3), np.zeros((0, 3)), free=FreeRays(np.ones((2, 3)), np.zeros(2)))
    with pytest.raises(InputError, match="free.ends"):
        hm.update(np.zeros(3), np.zeros((0, 3)), free=FreeRays(np.full((1, 3), np.nan), np.ones(1)))


def test_process_from_images_reports_the_front_end(dive, tmp_path, capsys):  # noqa: F811
    out, _ = dive
    prior = [] if WEIGHTS.exists() else ["--set", 'fusion.experts=["hilbert", "mirror"]']

    def process(name, *extra):
        args = ["process", str(out), "-p", str(out.with_suffix(".target.toml")), "-p", str(CI),
                "--points-topic", IMAGE_TOPIC, "--out", str(tmp_path / name), "--no-rerun",
                "--no-mcap", "--set", "sonar.arc_samples=4", *prior, *extra]  # fmt: skip
        assert run(args) == 0
        return json.loads((tmp_path / name / "d.summary.json").read_text())

    s = process("off")
    table = capsys.readouterr().out
    fls = s["input"]["source"]["fls"]
    assert s["counts"]["frames"] <= fls["pings"] - fls["empty_pings"] and fls["returns"] > 0
    assert fls["free_rays"] == 0 and fls["no_return_beams"] > 0
    assert "FLS front end" in table and f"{fls['pings']} pings" in table
    on = process("on", "--set", "sonar.free_no_return=true")["input"]["source"]["fls"]
    assert on["free_rays"] == 4 * on["no_return_beams"] > 0
    a, b = np.load(tmp_path / "off" / "d.fused.npz"), np.load(tmp_path / "on" / "d.fused.npz")
    assert any(not np.array_equal(a[k], b[k]) for k in a.files)  # the free space changed the map
