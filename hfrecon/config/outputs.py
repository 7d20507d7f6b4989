"""The sections of what a run writes: the mesh and the output files. Every default lives in
hfrecon.config."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from hfrecon.config.fields import Bool, Float, Int, Stem
from hfrecon.config.sections import Section


class MeshConfig(Section):
    level: Float = Field(
        default=0.6, gt=0, lt=1, description="Marching-cubes iso level on P(occupied)."
    )
    min_component_faces: Int = Field(
        default=20, ge=0, description="Connected components with fewer faces are removed."
    )
    smooth_iterations: Int = Field(default=0, ge=0, description="Taubin smoothing iterations.")
    decimate_faces: Int = Field(
        default=0, ge=0, description="Decimate to this many faces; 0 keeps all."
    )
    ridge: Bool = Field(
        default=True, description="Thin the fused grid to the ridge of P before meshing."
    )
    ridge_sigma: Float = Field(
        default=1.2, ge=0, description="Gaussian smoothing of P for the ridge test, cells."
    )
    ridge_space: Literal["p", "logit"] = Field(
        default="logit", description="The ridge test on P itself or on its log-odds."
    )

    @model_validator(mode="after")
    def _ridge_level(self) -> MeshConfig:
        if self.ridge and not 0.5 < self.level < 1.0:
            raise ValueError(f"ridge needs level in (0.5, 1), got {self.level} (or ridge=false)")
        return self


class OutputConfig(Section):
    name: Stem | None = Field(
        default=None, description="Output file stem; None uses the log's name."
    )
    every: Int = Field(
        default=50, ge=1, description="Query the grids, fuse, mesh and write them every N frames."
    )
    rerun: Bool = Field(default=True, description="Write the Rerun recording (.rrd).")
    mcap: Bool = Field(default=True, description="Write the Foxglove-viewable MCAP.")
    threads: Bool = Field(
        default=True,  # side pass x0.80 wall (issue-18-speed-6.md), x0.64-0.78 more (-overlap-10)
        description="Overlap independent work on other threads (the output frames' prior runs,"
        " fusion and meshing beside the frame loop, the prior's gate beside its grid and samples;"
        " off in `hfrecon batch -j N>1`, whose runs share the cores); the outputs are the same"
        " bytes either way.",
    )
    gate_process: Bool = Field(
        default=False,
        description="Run the prior's gate in a worker process beside its grid and samples (a"
        " second core without the GIL); the outputs are the same bytes either way.",
    )
    skip_unread_frames: Bool = Field(
        default=True,
        description="When no sink reads a frame's grids (no .rrd, no .mcap), compute the outputs"
        " and run the prior only for the final result; its files are the same bytes either way.",
    )
    sink_thread: Bool = Field(
        default=True,
        description="Write the viewer files (.rrd, .mcap) on a thread of their own while the frame"
        " loop goes on; the outputs are the same bytes either way.",
    )
    display_threshold: Float = Field(
        default=0.5, ge=0, le=1, description="Cells above this probability are shown as voxels."
    )
    mcap_zstd_level: Int = Field(
        default=1,  # side pass: 1.55 -> 1.0 CPU s for the .mcap, 29.9 -> 33.6 MB (issue 18)
        ge=1,
        le=19,
        description="zstd level of the MCAP's chunks (3 is zstd's own default: ~10% smaller"
        " files for ~0.5 s more CPU on the side pass); the messages are the same at any level.",
    )
