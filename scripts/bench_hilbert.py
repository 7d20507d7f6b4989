"""Benchmark: hfrecon's Hilbert map against OctoMap on the same frames, in one process.

Frames: `sample_logs/side_pass.mcap` (+ `side_pass.truth.npz`) when present, cropped as the
pipeline crops them and scored on the target box as `hfrecon evaluate` scores it; with
`--synthetic` (or without the log) a synthetic side pass of the same size (FLS 130 x 20 deg,
128 x 24 beams, ~200 frames at 5 Hz, ray cast with open3d against an aircraft-sized shape
of boxes on a flat seabed).
Prints update throughput (input points/s), query throughput (points/s; OctoMap `getLabels`;
Hilbert `query` on the cell centres and `query_grid` on the grid), wall and process-CPU time,
occupancy ROC-AUC against the true surface band (cells within one cell of the true surface are
occupied) on the target box + margin, the ratios, core count and versions. Numba JIT compile time
is excluded (a warm-up map is built and queried before any timing).

    nice python3 scripts/bench_hilbert.py [--frames 200] [--set hilbert.key=value ...]
    nice python3 scripts/bench_hilbert.py --log SUITE/f18-port-near.mcap --repeat 3
    nice python3 scripts/bench_hilbert.py -p pipelines/bayes-seabed.toml --also-default

With --repeat N each map is built N times from scratch and its fastest build (CPU) is kept.
`-p FILE` (repeatable) layers pipeline files under the `--set`s; `--also-default` also builds
the default map in the same process (the builds alternate) and prints its update ratio and
the variant's CPU against it (x the default's).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

import numpy as np

from hfrecon.config import load_config
from hfrecon.geometry import make_T, rpy_matrix
from hfrecon.mapping import HilbertMap
from hfrecon.mapping.octomap_baseline import octomap_tree, tree_to_grid
from hfrecon.types import GridSpec

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs" / "side_pass.mcap"

# aircraft-sized shape: (centre xyz, size xyz) boxes, metres; seabed at z = 0
BOXES = [
    ((0.0, 0.0, 1.3), (12.0, 1.6, 1.6)),  # fuselage
    ((0.5, 0.0, 1.3), (2.5, 12.0, 0.3)),  # wings
    ((-5.4, 0.0, 2.7), (1.2, 0.2, 1.6)),  # fin
    ((-5.4, 0.0, 1.6), (1.0, 4.0, 0.15)),  # tailplane
]
TARGET_CENTRE = np.array([0.0, 0.0, 1.75])
TARGET_SIZE = np.array([12.0, 12.0, 3.5])


def _scene():
    """open3d RaycastingScene of the boxes and a 200 m seabed; returns (scene, target-only)."""
    import open3d as o3d

    def box(c, s):
        m = o3d.geometry.TriangleMesh.create_box(*s)
        m.translate(np.asarray(c) - np.asarray(s) / 2)
        return o3d.t.geometry.TriangleMesh.from_legacy(m)

    scene, target = o3d.t.geometry.RaycastingScene(), o3d.t.geometry.RaycastingScene()
    for c, s in BOXES:
        scene.add_triangles(box(c, s))
        target.add_triangles(box(c, s))
    scene.add_triangles(box((0.0, 0.0, -0.05), (200.0, 200.0, 0.1)))
    return scene, target


def synthetic_frames(n_frames: int, seed: int = 0):
    """A side pass: FLS looking to port, pitched down 20 deg, passing 10 m abeam at 4.5 m."""
    import open3d as o3d

    scene, _ = _scene()
    rng = np.random.default_rng(seed)
    az = np.radians(np.linspace(-65, 65, 128))
    el = np.radians(np.linspace(-10, 10, 24))
    A, E = np.meshgrid(az, el, indexing="ij")
    dirs_s = np.stack([np.cos(E) * np.cos(A), np.cos(E) * np.sin(A), np.sin(E)], -1).reshape(-1, 3)
    frames = []
    for x in np.linspace(-25.0, 25.0, n_frames):
        T = make_T(rpy_matrix(np.array([0.0, 20.0, 90.0])), np.array([x, -10.0, 4.5]))
        o, d = T[:3, 3], dirs_s @ T[:3, :3].T
        rays = np.concatenate([np.broadcast_to(o, d.shape), d], 1).astype(np.float32)
        t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
        ok = t < 30.0
        r = t[ok] + rng.normal(0.0, 0.02, ok.sum())
        frames.append((o.copy(), o + d[ok] * r[:, None]))
    return frames


def truth_band(spec: GridSpec) -> np.ndarray:
    """Cells within one cell of the true surface (target and seabed), (nx,ny,nz) bool."""
    import open3d as o3d

    _, target = _scene()
    c = spec.centres()
    d_t = target.compute_distance(o3d.core.Tensor(c.astype(np.float32))).numpy()
    d_seabed = np.abs(c[:, 2])
    return (np.minimum(d_t, d_seabed) <= spec.resolution).reshape(spec.shape)


def target_grid(resolution: float, margin: float = 0.5) -> GridSpec:
    lo = TARGET_CENTRE - TARGET_SIZE / 2 - margin
    nx, ny, nz = (int(v) for v in np.ceil((TARGET_SIZE + 2 * margin) / resolution))
    return GridSpec(origin=lo + resolution / 2, resolution=resolution, shape=(nx, ny, nz))


def log_frames(cfg, log: Path = SAMPLE):
    """A log's frames (default the side-pass sample log; `<stem>.target.toml` and
    `<stem>.truth.npz` beside it), cropped as the pipeline crops them (range limits,
    workspace bounds), its target-box grid, and (occupied, ignored) cell labels from the
    truth: occupied = within one cell of the true target surface, seabed-only band ignored,
    exactly as `hfrecon evaluate` labels cells."""
    from hfrecon.evaluation import Truth, surface_band
    from hfrecon.geometry import TargetFrame
    from hfrecon.io.mcap_source import open_frames
    from hfrecon.workspace import Workspace

    cfg = load_config([log.with_suffix(".target.toml")], [])
    t = cfg.target
    target = TargetFrame.from_pose(t.center, t.rpy_deg, t.size)
    ws = Workspace.from_config(target, cfg.workspace)
    w = cfg.workspace
    frames = []
    for f in open_frames(log):
        r = np.linalg.norm(f.points, axis=1)
        pts = f.points_world()[(r >= w.min_range) & (r <= w.max_range)]
        frames.append((np.array(f.origin_world), pts[ws.inside(pts)]))
    corners = target.corners_world()
    lo, hi = corners.min(axis=0) - w.margin, corners.max(axis=0) + w.margin
    nx, ny, nz = (int(v) for v in np.ceil((hi - lo) / w.resolution))
    spec = GridSpec(origin=lo + w.resolution / 2, resolution=w.resolution, shape=(nx, ny, nz))
    mask = target.inside(spec.centres()).reshape(spec.shape)
    occ, ign = surface_band(Truth.load(log.with_suffix(".truth.npz")), spec, mask)
    return frames, spec, occ, mask & ~ign


def _auc(band: np.ndarray, p: np.ndarray) -> float:
    from sklearn.metrics import roc_auc_score

    return float(roc_auc_score(band.ravel(), p.ravel()))


def _timed(fn) -> tuple[float, float]:
    """(wall, process CPU) seconds of fn(); CPU time is what counts on a shared machine."""
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def _cpu(t: tuple[float, float]) -> float:
    return t[1]


def _rate(n: int, t: tuple[float, float]) -> str:
    return f"{n / t[0]:,.0f} (cpu {n / t[1]:,.0f})"


def _warm_up(cfg) -> None:
    """Compile every numba kernel once, so no timing below includes JIT compilation."""
    hm = HilbertMap.from_config(cfg, seed=0)
    rng = np.random.default_rng(1)
    hm.update(np.zeros(3), rng.normal(size=(200, 3)) + 5.0)
    hm.query(rng.normal(size=(100, 3)) + 5.0)
    hm.query_grid(GridSpec(origin=np.full(3, 4.0), resolution=0.1, shape=(5, 5, 5)))


def _versions() -> str:
    import numba
    import open3d

    try:
        from importlib.metadata import version

        octo = version("octomap-python")
    except Exception:  # noqa: BLE001 - a version string is only informative
        octo = "?"
    return (
        f"python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__},"
        f" octomap-python {octo}, open3d {open3d.__version__}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument(
        "--frames", type=int, default=None, help="First N frames (default all; synthetic 200)."
    )
    ap.add_argument("--synthetic", action="store_true", help="The synthetic scene, not the log.")
    ap.add_argument(
        "--log",
        type=Path,
        default=SAMPLE,
        help="An MCAP log with <stem>.target.toml and <stem>.truth.npz beside it (a suite dive).",
    )
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("-p", "--pipeline", dest="pipelines", action="append", default=[], type=Path)
    ap.add_argument("--also-default", action="store_true", help="Also time the default map.")
    ap.add_argument("--skip-octomap", action="store_true", help="Hilbert map only (tuning).")
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="Build each map this many times from scratch and keep the fastest build of each"
        " (a shared machine: the least disturbed run).",
    )
    args = ap.parse_args()
    cfg = load_config(args.pipelines, overrides=args.overrides)
    res = cfg.workspace.resolution

    if args.log.exists() and not args.synthetic:
        frames, spec, band, keep = log_frames(cfg, args.log)
        frames = frames[: args.frames]
        source = f"{args.log} ({len(frames)} frames, cropped to the workspace)"
    else:
        frames = synthetic_frames(args.frames or 200)
        source = f"synthetic side pass ({len(frames)} frames)"
        spec = target_grid(res)
        band = truth_band(spec)
        keep = np.ones(spec.shape, bool)
    n_in = sum(len(p) for _, p in frames)
    print(f"frames: {source}; {n_in} points, {n_in / len(frames):.0f} per frame")
    print(
        f"grid: {spec.shape} at {res} m; {keep.sum()} cells scored, {band[keep].sum()} in the band"
    )

    base = load_config()
    _warm_up(cfg.hilbert)
    if args.also_default:
        _warm_up(base.hilbert)
    u_h = u_d = (np.inf, np.inf)
    for _ in range(max(1, args.repeat)):
        if args.also_default:
            hd = HilbertMap.from_config(base.hilbert, seed=base.seed)
            u_d = min(u_d, _timed(lambda hd=hd: [hd.update(o, p) for o, p in frames]), key=_cpu)
        hm = HilbertMap.from_config(cfg.hilbert, seed=cfg.seed)
        u_h = min(u_h, _timed(lambda hm=hm: [hm.update(o, p) for o, p in frames]), key=_cpu)
    q = spec.centres()
    q_h = min((_timed(lambda: hm.query(q)) for _ in range(3)), key=lambda t: t[0])
    g_h = min((_timed(lambda: hm.query_grid(spec)) for _ in range(3)), key=lambda t: t[0])
    p_h = hm.query_grid(spec)
    auc_h = _auc(band[keep], p_h[keep])
    print(
        f"hilbert: update {_rate(n_in, u_h)} input pts/s"
        f" ({1e3 * u_h[0] / len(frames):.1f} ms/frame),"
        f" query {_rate(len(q), q_h)} pts/s, query_grid {_rate(len(q), g_h)} cells/s,"
        f" AUC {auc_h:.4f}, {hm.num_anchors} anchors, {hm.nbytes / 2**20:.1f} MiB"
    )
    if args.skip_octomap:
        return
    box = {}
    u_o = (np.inf, np.inf)
    for _ in range(max(1, args.repeat)):
        u_o = min(u_o, _timed(lambda: box.update(tree=octomap_tree(frames, res))), key=_cpu)
    tree = box["tree"]
    q_o = min((_timed(lambda: tree.getLabels(q)) for _ in range(3)), key=lambda t: t[0])
    auc_o = _auc(band[keep], tree_to_grid(tree, spec)[keep])
    print(
        f"octomap: update {_rate(n_in, u_o)} input pts/s"
        f" ({1e3 * u_o[0] / len(frames):.1f} ms/frame),"
        f" getLabels {_rate(len(q), q_o)} pts/s, AUC {auc_o:.4f}"
    )
    print(
        f"ratios hilbert/octomap (wall | cpu): update {u_o[0] / u_h[0]:.1f}x | "
        f"{u_o[1] / u_h[1]:.1f}x (need >= 20 on cpu); query {q_o[0] / q_h[0]:.2f}x | "
        f"{q_o[1] / q_h[1]:.2f}x (need >= 3 on cpu), query_grid {q_o[0] / g_h[0]:.1f}x; "
        f"AUC {auc_h:.4f} vs {auc_o:.4f}"
    )
    if args.also_default:
        print(
            f"default map: update {_rate(n_in, u_d)} input pts/s"
            f" ({1e3 * u_d[0] / len(frames):.1f} ms/frame), ratio hilbert/octomap (wall | cpu)"
            f" {u_o[0] / u_d[0]:.1f}x | {u_o[1] / u_d[1]:.1f}x; this map's update CPU"
            f" x{u_h[1] / u_d[1]:.2f} the default's"
        )
    omp = os.environ.get("OMP_NUM_THREADS", "unset")
    print(f"OMP_NUM_THREADS={omp} (OctoMap's insertPointCloud uses OpenMP)")
    print(f"cores: {os.cpu_count()}; {_versions()}; JIT compile time excluded (warm-up first)")


if __name__ == "__main__":
    main()
