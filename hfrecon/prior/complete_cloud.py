"""`hfrecon prior complete` as a library call: read a partial cloud (and optionally its truth),
complete it with the prior, write the completed cloud and a PNG, score it against the truth."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hfrecon.errors import InputError


@dataclass(frozen=True)
class CompletionResult:
    """What `complete_cloud` read and wrote."""

    input_points: int
    length: float  # metres
    cloud: Path
    figure: Path
    scores: dict[str, float] = field(default_factory=dict)  # against the truth, if given


def complete_cloud(
    cloud: Path,
    *,
    weights: str | Path,
    out: Path | None,
    truth: Path | None,
    length: float | None,
    n: int,
    temperature: float,
    seed: int,
    atol: float,
    rtol: float,
    chunk: int,
    on_stage=None,
) -> CompletionResult:
    """Complete `cloud` (target frame, metres; world frame when `truth` is a simulate
    `X.truth.npz`, whose T_world_target and size then place it). `on_stage(text)` is called as
    each stage begins. Writes `out` (default `<cloud>.completed.npy`) and `out` with .png."""
    import torch

    from hfrecon.geometry import invert, transform_points
    from hfrecon.prior.checkpoint import load_prior_weights, resolve_weights
    from hfrecon.prior.cloud_io import read_cloud, write_cloud
    from hfrecon.prior.completion import complete_unit
    from hfrecon.prior.dataset import Normalisation
    from hfrecon.prior.plots import plot_completion
    from hfrecon.truth import Truth

    def stage(text: str) -> None:
        if on_stage:
            on_stage(text)

    stage("reading the clouds")
    pts = read_cloud(cloud)
    T_world_target, truth_pts = None, None
    if truth is not None and truth.suffix == ".npz":
        frame = Truth.load(truth)
        T_world_target = frame.T_world_target
        truth_pts = transform_points(invert(T_world_target), frame.surface_points)
        pts = transform_points(invert(T_world_target), pts)
        length = length or float(frame.target_size[0])
    elif truth is not None:
        truth_pts = read_cloud(truth)
    if length is None:
        length = float(np.ptp((truth_pts if truth_pts is not None else pts)[:, 0]))
    if not length > 0:
        raise InputError("cannot tell the target length: pass --length")
    stage("loading the prior")
    w = load_prior_weights(resolve_weights(weights))
    card = w["card"]
    stage(f"encoding {len(pts)} points, decoding {n} samples")
    with torch.no_grad():
        done = length * complete_unit(
            w["model"],
            Normalisation(*w["normalisation"]),
            pts / length,
            n,
            encoder_points=int(card.get("encoder_points", 512)),
            mirror="mirror" in str(card.get("encoder_input", "")),
            temperature=temperature,
            seed=seed,
            atol=atol,
            rtol=rtol,
            chunk=chunk,
        )
    stage("writing the cloud and the figure")
    out = out or cloud.with_name(cloud.stem + ".completed.npy")
    write_cloud(out, done if T_world_target is None else transform_points(T_world_target, done))
    png = out.with_suffix(".png")
    panels = [("partial input", pts), ("completion", done)]
    if truth_pts is not None:
        panels.append(("truth", truth_pts))
    plot_completion(png, panels)
    scores = {}
    if truth_pts is not None:
        from hfrecon.prior.metrics import completion_scores

        scores = completion_scores(done, truth_pts)
    return CompletionResult(len(pts), length, out, png, scores)
