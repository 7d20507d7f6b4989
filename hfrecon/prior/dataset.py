"""Shape-prior training data: meshes -> area-weighted surface samples in the unit-length target
frame, partial-view visibility masks, and the model-coordinate normalisation stored with the
weights.

Canonical frame: the target frame of `hfrecon.meshes.load_target` (x forward, y left, z up,
centred on the bounding box) scaled so the x extent (the target's length) is 1. This is the
frame the pipeline knows a priori (`target.size[0]` is the length), so the prior needs no
per-shape normalisation at run time. Model coordinates are
`x_model = (R_model_target @ x_unit - mean) / std` with R = I, `mean` the per-axis mean and
`std` one scalar std over all training points (the ShapeNet convention of PointFlow).

The sampled set is cached as one npz (`points (S, N, 3) float32`, `views (S, V, N/8) uint8`
packed visibility bits, `names`, `split`); meshes and derived point sets are never committed.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hfrecon.atomic import atomic_open
from hfrecon.errors import InputError, OutputError
from hfrecon.types import Mesh

MESH_SUFFIXES = (".ac", ".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
CACHE_VERSION = 3


@dataclass
class ShapeSet:
    """Sampled shapes of one split: points (S, N, 3) unit-length target frame, visibility
    masks (S, V, N) bool of partial views, and the shape names."""

    points: np.ndarray
    views: np.ndarray
    names: list[str]

    def __len__(self) -> int:
        return len(self.names)


@dataclass
class Normalisation:
    """Model coordinates: x_model = (R_model_target @ x_unit - mean) / std."""

    R_model_target: np.ndarray  # (3, 3)
    mean: np.ndarray  # (3,)
    std: float

    @classmethod
    def fit(cls, points: np.ndarray) -> Normalisation:
        """Per-axis mean, one scalar std over all points (S, N, 3), identity rotation."""
        flat = points.reshape(-1, 3).astype(np.float64)
        mean = flat.mean(0)
        return cls(np.eye(3), mean, float((flat - mean).std()))

    def to_model(self, x_unit: np.ndarray) -> np.ndarray:
        """(..., 3) unit-length target frame -> model coordinates."""
        return ((x_unit @ self.R_model_target.T) - self.mean) / self.std

    def to_unit(self, x_model: np.ndarray) -> np.ndarray:
        """(..., 3) model coordinates -> unit-length target frame."""
        return (x_model * self.std + self.mean) @ self.R_model_target

    def as_dict(self) -> dict:
        """Plain containers, the weights-file `normalisation` entry."""
        return {
            "R_model_target": self.R_model_target.tolist(),
            "mean": [float(v) for v in self.mean],
            "std": float(self.std),
        }

    @classmethod
    def from_dict(cls, d: dict) -> Normalisation:
        """Inverse of `as_dict`."""
        return cls(np.asarray(d["R_model_target"], float), np.asarray(d["mean"], float), d["std"])


def sample_surface(mesh: Mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points (n, 3) uniformly on the mesh surface (triangles chosen by area)."""
    from hfrecon.meshes import sample_surface as _sample

    return _sample(mesh, n, rng)[0]


def flightgear_split(
    json_path: str | Path, root: str | Path, hint: str = ""
) -> dict[str, list[Path]]:
    """The `train` and `val` mesh paths of a split file, relative to `root` or to the folder
    its package unpacks them into under `root` (the split's own `root` entry); every file must
    exist (InputError naming how many are missing, plus `hint`)."""
    json_path, root = Path(json_path), Path(root)
    try:
        spec = json.loads(json_path.read_text())
        lists = {k: list(spec[k]) for k in ("train", "val")}
    except OSError as e:
        raise InputError(f"{json_path}: cannot read the split file ({e.strerror})") from None
    except (ValueError, KeyError, TypeError) as e:
        raise InputError(f"{json_path}: not a split file with train and val lists ({e})") from None
    inner = root / str(spec.get("root", ""))
    if spec.get("root") and inner.is_dir():
        root = inner
    paths = {k: [root / p for p in v] for k, v in lists.items()}
    missing = [p for v in paths.values() for p in v if not p.is_file()]
    if missing:
        n = sum(len(v) for v in paths.values())
        first = missing[0].relative_to(root)
        raise InputError(
            f"{root}: {len(missing)} of the {n} meshes of {json_path.name} are missing "
            f"(first: {first}){'; ' + hint if hint else ''}"
        )
    return paths


def folder_split(folder: str | Path, val_every: int = 10) -> dict[str, list[Path]]:
    """Every mesh file under a folder (sorted); every `val_every`-th one goes to val."""
    files = sorted(p for p in Path(folder).rglob("*") if p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise InputError(f"{folder}: no mesh files ({', '.join(MESH_SUFFIXES)}) found")
    val = files[val_every - 1 :: val_every] if len(files) >= val_every else []
    return {"train": [p for p in files if p not in val], "val": val}


def _cache_key(paths: dict[str, list[Path]], n_points: int, n_views: int, seed: int) -> str:
    text = json.dumps(
        [CACHE_VERSION, {k: [str(p) for p in v] for k, v in paths.items()}, n_points, n_views, seed]
    )
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def build_shape(path: Path, n_points: int, n_views: int, seed: list[int]) -> tuple:
    """One mesh -> (points (N, 3) float32 unit length, packed view masks (V, N/8) uint8)."""
    from hfrecon.meshes import load_target
    from hfrecon.prior.partial import random_pass_views

    mesh = load_target(path, 1.0)
    rng = np.random.default_rng(seed)
    points = sample_surface(mesh, n_points, rng)
    masks = random_pass_views(mesh, points, n_views, rng)
    return points.astype(np.float32), np.packbits(masks, axis=1)


def build_dataset(
    paths: dict[str, list[Path]],
    cache_dir: str | Path,
    *,
    n_points: int = 10000,
    n_views: int = 16,
    seed: int = 0,
    progress=None,
) -> dict[str, ShapeSet]:
    """Sample every split (cached as npz under `cache_dir`); returns split -> ShapeSet."""
    if n_points % 8:
        raise InputError(f"n_points must be a multiple of 8 (got {n_points})")
    cache = Path(cache_dir) / f"prior-data-{_cache_key(paths, n_points, n_views, seed)}.npz"
    if not cache.is_file():
        arrays = {}
        for k, (split, files) in enumerate(paths.items()):
            if not files:
                continue
            pts, views = [], []
            for i, path in enumerate(files):
                p, v = build_shape(path, n_points, n_views, [seed, k, i])
                pts.append(p)
                views.append(v)
                if progress is not None:
                    progress(split, i + 1, len(files))
            arrays[f"{split}_points"] = np.stack(pts)
            arrays[f"{split}_views"] = np.stack(views)
            arrays[f"{split}_names"] = np.array([str(p) for p in files])
        try:
            cache.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"{cache.parent}: cannot create folder ({e.strerror})") from None
        with atomic_open(cache) as f:
            np.savez_compressed(f, **arrays)
    data = np.load(cache)
    out = {}
    for split in paths:
        if f"{split}_points" in data:
            pts = data[f"{split}_points"]
            views = np.unpackbits(data[f"{split}_views"], axis=2).astype(bool)
            out[split] = ShapeSet(pts, views, [str(s) for s in data[f"{split}_names"]])
    return out
