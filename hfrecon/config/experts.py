"""The sections of the experts: the shape prior and the mirror (the fusion: hfrecon.config.fusion;
the Hilbert map: hfrecon.config.hilbert; the mesh and the written files: hfrecon.config.outputs).
Every default lives in hfrecon.config."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field, model_validator

from hfrecon.config.fields import Bool, Float, Int, removed_enabled
from hfrecon.config.sections import Section

#: the prior's ODE solvers (hfrecon.prior.density.solver_options)
SOLVER = r"^(dopri5|(euler|midpoint|heun2|heun3|rk4):[1-9][0-9]*)$"


class PriorConfig(Section):
    weights: str = Field(
        default="default",
        description="Prior weights file; 'default' is the aircraft prior shipped.",
    )
    min_points: Int = Field(
        default=200, ge=1, description="Measured target points needed before the prior first runs."
    )
    regrow_fraction: Float = Field(
        default=3.0, ge=0, description="Run again when the target cloud grew by this share since."
    )
    encoder_points: Int = Field(
        default=2048, ge=16, description="Points fed to the encoder (subsampled)."
    )
    mirror_input: Bool = Field(
        default=False, description="Feed the encoder the measured points plus their mirror image."
    )
    num_samples: Int = Field(
        default=512, ge=1, description="Completion samples decoded from the flow."
    )
    temperature: Float = Field(
        default=0.8, gt=0, description="Std of the Gaussian decoded samples."
    )
    mass: Float = Field(
        default=0.9,
        gt=0,
        lt=1,
        description="Share of the shape's probability mass that P_g >= 0.5 holds.",
    )
    atol: Float = Field(default=1e-3, gt=0, description="dopri5 absolute tolerance (solver).")
    rtol: Float = Field(default=1e-3, gt=0, description="dopri5 relative tolerance (solver).")
    chunk: Int = Field(default=8192, ge=1, description="Query points per solver call.")
    solver: str = Field(
        default="rk4:3",  # 12 evaluations; suite end to end: mean F -0.0001 against rk4:4 (flow-12)
        pattern=SOLVER,
        description="ODE solver of the gate's log-likelihood and the completion samples: "
        "'dopri5' (adaptive, atol/rtol) or 'NAME:STEPS', a fixed grid of STEPS equal steps "
        "(NAME rk4, heun3, heun2, midpoint or euler).",
    )
    occupancy_solver: str = Field(
        default="rk4:4",  # rk4:3 (flow-12): P_g within 0.024, x0.70 of the grid's CPU, but
        # the orbit's fused F 0.9719 -> 0.9714 under its Bayesian Hilbert map's 0.9718 (lead)
        pattern=SOLVER,
        description="ODE solver of P_g and its calibration samples (as solver; 'dopri5' runs at "
        "occupancy_tol).",
    )
    dtype: Literal["float32", "float64"] = Field(
        default="float32",
        description="Float type of the flow at run time (float64 for conformance).",
    )
    occupancy_tol: Float = Field(
        default=1e-3, gt=0, description="dopri5 atol = rtol for P_g (occupancy_solver)."
    )
    calibration_samples: Int = Field(
        default=512,
        ge=16,
        description="Decoded samples that calibrate the density -> P_g map per latent.",
    )
    grid_eps: Float = Field(
        default=0.005,
        gt=0,
        lt=0.5,
        description="P_g below which a grid's unevaluated rim stops growing.",
    )
    calibration_seed: Int = Field(
        default=0,
        ge=0,
        description="Seed of the decoded samples that calibrate P_g (same seed, same P_g).",
    )
    grid_mode: Literal["coarse", "band", "adaptive"] = Field(
        default="coarse",
        description="P_g grid: 'coarse' at fusion.prior_resolution, interpolated; 'band' adds the "
        "flow at cell resolution near the measured/mirrored surface and the prior's own surface; "
        "'adaptive' every cell within ~0.01 of the dense grid (a lattice of grid_strides cells, "
        "tricubic, finer lattices down to the cells where its probes miss; "
        "hfrecon/prior/pg_adaptive.py).",
    )
    grid_strides: tuple[Int, Int, Int] = Field(
        default=(6, 6, 2), description="grid_mode 'adaptive': lattice strides (x, y, z), cells."
    )
    grid_tol: Float = Field(
        default=0.003,
        gt=0,
        description="grid_mode 'adaptive': a block goes to the finer lattice where its cubic "
        "misses the flow at its centre (or the finer lattice's estimate exceeds this), P_g.",
    )
    grid_screen: Float = Field(
        default=0.005,
        gt=0,
        description="grid_mode 'adaptive': blocks whose 4th-difference estimate is below this "
        "(P_g) are not probed.",
    )
    grid_spread: Float = Field(
        default=3.0,
        gt=0,
        description="grid_mode 'adaptive': a probe missing by more than this x grid_tol sends "
        "the block's 26 neighbours to the finer lattice too.",
    )
    grid_order: Float = Field(
        default=2.5,
        gt=0,
        description="grid_mode 'adaptive': a finer lattice's error = the coarser one's measured "
        "miss / r^this (r times the nodes an axis).",
    )
    grid_axes: Float = Field(
        default=0.2,
        ge=0,
        le=1,
        description="grid_mode 'adaptive': a refined block's next lattice halves only the axes "
        "whose 4th difference is >= this x the block's largest; 0: every axis.",
    )
    grid_fine_tol: Float = Field(
        default=0.004,
        gt=0,
        description="grid_mode 'adaptive': grid_tol on the finer lattices (a refined block's "
        "estimate, P_g); grid_tol stays the first lattice's probes'.",
    )
    band_width: Float = Field(
        default=0.3, gt=0, description="Half-width of grid_mode 'band' around measured points, m."
    )
    threads: Int = Field(
        default=1, ge=0, description="Torch threads for the prior; 0 = torch's default (all cores)."
    )
    # issue 18 (fifteenth pass): a prior run that only the live view reads (every run before
    # the final one: the .rrd/.mcap's output frames) is a preview. The final run (or, when the
    # cloud did not grow after the last preview, that preview again in full under its own
    # seed) makes the written files, so they are the same bytes with or without previews.
    preview: Bool = Field(
        default=True,
        description="The prior runs before the final one (read by the live view only) are "
        "previews: P_g on preview_resolution's lattice, preview_gate_draws gate draws, "
        "preview_calibration_samples calibration samples.",
    )
    preview_resolution: Float = Field(
        default=2.0,  # side pass: 5.6x fewer nodes than 1 m (P_g 0.71 -> 0.13 CPU s), coarser
        ge=0,
        description="A preview's P_g lattice (coarse grid, then trilinear), m; 0: "
        "fusion.prior_resolution.",
    )
    preview_gate_draws: Int = Field(
        default=1,  # at most 1/3 of the gate's flow (a settled score stops at one draw anyway)
        ge=1,
        description="Encoder draws a preview's gate averages (gate_draws: the final run's).",
    )
    preview_calibration_samples: Int = Field(
        default=128,  # a calibration is ~0.2 CPU s at 512 (side pass): ~0.4 s of a preview's 0.7
        ge=16,
        description="Decoded samples that calibrate a preview's P_g and gate level "
        "(calibration_samples: the final run's).",
    )
    # issue 16: the final result's blind cells read P_g at cell resolution (fusion_blind.py;
    # the default since the ninth pass, docs/dev-notes/issue-16-blind-9.md)
    blind_prior: Bool = Field(default=True, description="P_g in the final map's blind cells.")
    blind_samples: Int = Field(default=8192, ge=0, description="Samples whose band it reads.")
    blind_band: Float = Field(default=0.1, ge=0, description="Half-width of that band, m.")
    blind_coarse_min: Float = Field(default=0.9, ge=0, lt=1, description="Coarse P_g at least.")
    blind_floor: Float = Field(default=0.3, gt=0, lt=1, description="Its log-odds offset's P.")
    blind_min_p: Float = Field(default=0.9, ge=0.5, lt=1, description="Cell P_g at least.")
    blind_ridge_sigma: Float = Field(default=2.0, ge=0, description="P_g's ridge sigma, cells.")
    blind_stride: Int = Field(default=1, ge=1, description="Flow every n-th cell, trilinear.")
    blind_solver: str = Field(
        default="rk4:2",  # P_g within 0.05 of rk4:4's at half its cost (issue-16-band-8.md)
        pattern=SOLVER.replace("^(", "^(|", 1),
        description="Its ODE solver ('': the prior's)",
    )
    gate: Bool = Field(
        default=True, description="Weigh the prior by how well it explains the measured points."
    )
    gate_points: Int = Field(
        default=256, ge=16, description="Measured points whose log-likelihood the gate scores."
    )
    gate_draws: Int = Field(
        default=3, ge=1, description="Encoder draws the gate's score is averaged over."
    )
    gate_stop_margin: Float = Field(
        # 0.2 (2.5x the 3-draw mean's spread): 17 of 20 suite dives after one draw; 0.1: no
        # weight moved on the 20 dives nor the side pass's 3 runs (its draws 7 -> 4), the same
        # fused bytes (scripts/screen_gate.py, docs/dev-notes/issue-18-flow-12.md)
        default=0.1,
        ge=0,
        description="The gate's draws stop early once their running mean is this many nats"
        " beyond the calibrated range (the weight is then 0 or 1); 0: always gate_draws.",
    )
    gate_solver: str = Field(
        # rk4:2 (eighteenth session, docs/dev-notes/issue-18-knobs-18.md) with the card
        # recalibrated at it: the gate's CPU -0.3..-0.46 s a side pass; suite F -1e-4
        default="rk4:2",
        pattern=SOLVER.replace("^(", "^(|", 1),
        description="ODE solver of the gate's log-likelihoods and their completion level ('': the"
        " prior's solver and occupancy_solver)",
    )
    gate_shift: Float = Field(
        default=0.0,
        ge=0,
        description="Also score the box moved this many m either way along its y and take the "
        "lowest score (a one-sided view does not fix the plane of symmetry; the weights' card "
        "must be calibrated with the same shift: scripts/calibrate_gate.py); 0: off.",
    )
    gate_shift_share: Float | None = Field(
        default=None, gt=0, description="gate_shift at most this share of the box's length."
    )
    gate_trim: Float = Field(
        default=0.1, ge=0, lt=0.5, description="Share trimmed off each end of the gate's mean."
    )
    gate_full_quantile: Float = Field(
        default=0.01, description="Train views' score quantile (card) from which weight is 1."
    )
    gate_zero_quantile: Float = Field(
        default=0.01, description="Train views' score quantile (card) the zero point is below."
    )
    gate_seabed_threshold: Float = Field(
        default=0.15, gt=0, description="Seabed inlier distance of the gate's seabed fit, m."
    )
    gate_seabed_tilt: Float = Field(
        default=30.0,
        gt=0,
        le=30,
        description="Steepest plane the gate's seabed fit takes, degrees (30: the detector's fit; "
        "a hull side or a box face steeper than this is not seabed).",
    )
    gate_seabed_cut: Float | None = Field(
        default=None,
        gt=0,
        description="Height above the gate's seabed plane from which a point is scored, m "
        "(None: the detector's cut, max(detect.min_height, 3 sigma of the points below it)).",
    )
    gate_seabed_band: Float | None = Field(
        default=None, gt=0, description="Fit the gate's seabed on the points below the box's "
        "bottom face + this, m (a hull's flank or deck cannot win the fit); None: the whole crop.",
    )  # fmt: skip
    gate_zero_margin: Float = Field(
        default=0.5, ge=0, description="Weight 0 this many nats below gate_zero_quantile's score."
    )

    @model_validator(mode="before")
    @classmethod
    def _no_enabled(cls, data: Any) -> Any:
        return removed_enabled("prior", data)


class MirrorConfig(Section):
    seabed_clearance: Float | None = Field(
        default=0.4,
        ge=0,
        description="Cells this close above the seabed (or mirrored from there) are not mirrored, "
        "m; None mirrors everything.",
    )
    seabed_source: Literal["map", "hits"] = Field(
        default="map",
        description="Where the seabed height comes from: the Hilbert map's most occupied cell "
        "per column ('map'), or the heights of its measured hits ('hits', mapping/seabed_hits.py).",
    )
    seabed_quantile: Float = Field(
        default=0.5, ge=0, le=1, description="'hits': the quantile of each tile's seabed hits."
    )
    hull_clearance: Float | None = Field(
        default=None,
        ge=0,
        description="Cells from this high above the seabed up to seabed_clearance are mirrored "
        "where they continue a wall that stands on the seabed, m; None: not.",
    )
    hull_rolled: Bool = Field(
        default=False, description="hull_clearance also where the mirror plane is not vertical."
    )

    @model_validator(mode="before")
    @classmethod
    def _no_enabled(cls, data: Any) -> Any:
        return removed_enabled("mirror", data)
