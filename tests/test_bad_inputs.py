"""The bad-input corpus (tests/bad_input_corpus.py) through the CLI: for every case, the exit
code, no traceback, no raw numpy RuntimeWarning, the message, and what the output folder holds
afterwards; `info` where it tells something, and `info` and `process` agree on the fixed frame."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import pytest
from bad_input_corpus import CASES, preset_args

import hfrecon
from hfrecon.cli import run

ROOT = Path(__file__).parents[1]
PRESETS = [
    "-p",
    str(ROOT / "pipelines" / "hilbert-only.toml"),
    "-p",
    str(ROOT / "pipelines/ci.toml"),
]
# a run that fails while reading leaves nothing under a final name once hfrecon/run.py
# (issue 14.8) removes what it made; before it, process.py left the config behind
CLEANS_UP = (Path(hfrecon.__file__).parent / "run.py").exists()  # not find_spec: an editable
# install of another checkout answers for modules this tree lacks


def _run(args: list[str], capfd) -> tuple[int, str, str, list]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code = run(args)
    out, err = capfd.readouterr()
    return code, out, err, [w for w in caught if issubclass(w.category, RuntimeWarning)]


def _error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture
def case_input(request, tmp_path):
    folder = tmp_path / "in"
    folder.mkdir()
    case = CASES[request.param]
    return case, case.make(folder), tmp_path


@pytest.mark.parametrize("case_input", sorted(CASES), indirect=True)
def test_process(case_input, capfd):
    case, path, tmp = case_input
    out = tmp / "run"
    args = ["process", str(path), "--out", str(out), *preset_args(path), *PRESETS, *case.args]
    if not case.sinks:
        args += ["--no-rerun", "--no-mcap"]
    code, stdout, err, runtime_warnings = _run(args, capfd)
    assert "Traceback" not in stdout + err
    assert not runtime_warnings, [str(w.message) for w in runtime_warnings]
    assert code == case.code, err
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    if code:
        assert re.search(case.message, _error_line(err)), err
        if case.mid_run and not CLEANS_UP:
            assert len(left) <= 1 and all(n.endswith(".config.toml") for n in left), left
        else:
            assert left == [], left
        return
    (summary_path,) = out.glob("*.summary.json")
    summary = json.loads(summary_path.read_text())
    source = summary["input"]["source"]
    if case.message:
        assert any(re.search(case.message, w) for w in source["warnings"]), source["warnings"]
    else:
        assert source["warnings"] == []
    # a run that counts numpy's warnings into the summary must have none to count
    assert not [w for w in summary.get("warnings", []) if "numeric warning" in w]
    assert summary["counts"]["frames"] > 0 and source["fixed_frame"] == "map"
    outputs = {Path(p).resolve() for p in summary["outputs"].values()}
    assert all(p.parent == out.resolve() and p.is_file() for p in outputs)
    assert set(left) == {p.name for p in outputs} | {summary_path.name}
    assert ("mcap" in summary["outputs"]) == case.sinks
    if case.info:
        _check_info(path, case, capfd, source["fixed_frame"])


def _check_info(path, case, capfd, fixed_frame: str) -> None:
    code, out, err, runtime_warnings = _run(["info", str(path)], capfd)
    assert code == 0 and not runtime_warnings and "Traceback" not in out + err
    row = re.search(r"fixed frame\s*│\s*(\S+)", out)
    assert row and row.group(1) == fixed_frame, out  # info and process agree


INFO_CASES = sorted(n for n, c in CASES.items() if c.info and (c.code or c.info[0]))


@pytest.mark.parametrize("case_input", INFO_CASES, indirect=True)
def test_info(case_input, capfd):
    case, path, _ = case_input
    want_code, want = case.info
    code, out, err, runtime_warnings = _run(["info", str(path)], capfd)
    assert "Traceback" not in out + err and not runtime_warnings
    assert code == want_code, err
    if code:
        assert re.search(want, _error_line(err))
        return
    assert re.search(want, out + err), out + err
    if "TF cycle" in want:  # process refuses the log: info names no fixed frame either
        row = re.search(r"fixed frame\s*│\s*(.+?)\s*│", out)
        assert row and row.group(1).startswith("- (TF cycle:"), out


def test_every_case_says_what_hfrecon_does():
    assert all(c.does for c in CASES.values())
