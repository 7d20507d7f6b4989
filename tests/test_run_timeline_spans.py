"""scripts/run_timeline.py's per-thread stage spans (issue 18: where the tail of a run is)."""

import importlib.util
from pathlib import Path

_PATH = Path(__file__).resolve().parents[1] / "scripts" / "run_timeline.py"
_SPEC = importlib.util.spec_from_file_location("run_timeline_script", _PATH)
assert _SPEC is not None and _SPEC.loader is not None
_MOD = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(_MOD)
Timeline = _MOD.Timeline


def test_spans_list_each_threads_stages_in_order_with_adjacent_ones_merged():
    tl = Timeline()
    tl.main = 1
    tl.names = {1: "MainThread", 2: "hfrecon-mesh_0"}
    tl.stages = [
        (2, "meshing", 10.5, 10.9),
        (1, "hilbert_update", 10.0, 10.2),
        (2, "prior_blind", 10.0, 10.4),
        (2, "prior_blind", 10.42, 10.5),  # adjacent: merged
        (1, "hilbert_update", 10.3, 10.301),  # a gap and too short: dropped
    ]
    lines = tl.spans(10.0)
    assert lines[1] == "  main" and lines[3] == "  hfrecon-mesh_0"  # by their first stage
    assert lines[2].split() == ["0.00", "0.20", "0.20", "hilbert_update"]
    assert [ln.split()[-1] for ln in lines[4:]] == ["prior_blind", "meshing"]
    assert lines[4].split()[:3] == ["0.00", "0.50", "0.50"]
