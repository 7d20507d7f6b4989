"""Quantitative evaluation of a run against the simulator's ground truth.

What is measured, for every grid of a run (Hilbert-only, prior-only, mirror, fused) and for the
baselines built from the run's log (OctoMap with `--octomap`; per-cell hit counts and hit counts
plus their mirror image, always):

- Occupancy (`metrics`): ROC-AUC and best F1 over the cells of the target box. A cell is
  *occupied* when its centre lies within `band_cells` cells (default 1) of the true target
  surface (exact point-to-mesh distance), *free* otherwise; cells near the seabed but not near
  the target are left out.
- Surface (`metrics`): the target mesh that `process` writes (`meshing.Mesher.target` at the
  run's `meshing.level`; unknown = 0.5 is never occupied), sampled uniformly by area.
  Accuracy = distance of predicted points to the true mesh; completeness = distance of the true
  surface samples to the predicted mesh; precision / recall are the shares within `threshold_m`
  (default THRESHOLD_CELLS = 3 cells, 0.3 m at 0.1 m: the sample logs' sonar spreads a surface
  over +-0.2-0.3 m, so 0.1 m would score noise, not method), F-score their harmonic mean,
  Chamfer the mean of the two mean distances; also F-score at FSCORE_AT_M. Each is split into
  the seen and unseen parts of the truth; predicted points on the seabed are left out.
- Cells (`cells`): best-threshold F-score of the cell centres above a threshold.
- Occluded false positives (`observed`): cells above the level in the region no logged ray saw.

Modules: metrics, cells, observed (ray casting), baselines, runs (reading a run folder),
scoring (one run), report (tables, files), plots, floors (CI gates). The names below are the
package's public interface."""

from hfrecon.errors import InputError
from hfrecon.evaluation import baselines, cells, metrics, observed, runs, scoring
from hfrecon.evaluation.cells import cell_scores
from hfrecon.evaluation.floors import check_floors
from hfrecon.evaluation.metrics import (
    BAND_CELLS,
    FSCORE_AT_M,
    LEVEL,
    THRESHOLD_CELLS,
    UNKNOWN_EPS,
    MeshDistance,
    TruthIndex,
    extract_surface,
    occupancy_scores,
    sample_surface,
    surface_band,
    surface_metrics,
)
from hfrecon.evaluation.observed import (
    observed_from_hilbert,
    observed_mask,
    occluded_false_positives,
)
from hfrecon.evaluation.report import (
    TABLE_COLUMNS,
    lookup,
    markdown_table,
    report_markdown,
    table_rows,
    write_outputs,
)
from hfrecon.evaluation.runs import (
    RunGrids,
    default_truth_path,
    find_stem,
    load_run,
    log_frames,
    run_config,
)
from hfrecon.evaluation.scoring import (
    METHOD_LABELS,
    METHOD_ORDER,
    REPORT_FORMAT,
    Evaluation,
    evaluate_grids,
    evaluate_run,
)
from hfrecon.truth import Truth

__all__ = [
    "BAND_CELLS",
    "FSCORE_AT_M",
    "LEVEL",
    "METHOD_LABELS",
    "METHOD_ORDER",
    "REPORT_FORMAT",
    "TABLE_COLUMNS",
    "THRESHOLD_CELLS",
    "UNKNOWN_EPS",
    "Evaluation",
    "InputError",
    "MeshDistance",
    "RunGrids",
    "Truth",
    "TruthIndex",
    "baselines",
    "cell_scores",
    "cells",
    "check_floors",
    "default_truth_path",
    "evaluate_grids",
    "evaluate_run",
    "extract_surface",
    "find_stem",
    "load_run",
    "log_frames",
    "lookup",
    "markdown_table",
    "metrics",
    "observed",
    "observed_from_hilbert",
    "observed_mask",
    "occluded_false_positives",
    "occupancy_scores",
    "report_markdown",
    "run_config",
    "runs",
    "sample_surface",
    "scoring",
    "surface_band",
    "surface_metrics",
    "table_rows",
    "write_outputs",
]
