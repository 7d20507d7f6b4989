import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from hfrecon.cli import run

ROOT = Path(__file__).parents[1]


def test_help_lists_commands_and_is_light():
    # --help must not import the heavy stack (torch, open3d, rerun)
    code = (
        "import sys; from hfrecon.cli import run; run(['--help']);"
        "heavy = [m for m in ('torch', 'open3d', 'rerun') if m in sys.modules];"
        "print('HEAVY', heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout
    assert "config" in out
    assert "HEAVY []" in out


def test_config_show_prints_resolved_values(capsys):
    assert run(["config", "show", "--set", "hilbert.neighbours=5"]) == 0
    assert "neighbours = 5" in capsys.readouterr().out


def test_config_error_is_one_line_exit_1(capsys):
    assert run(["config", "show", "--set", "hilbert.neighbours=-1"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "hilbert.neighbours" in err


def test_version(capsys):
    from hfrecon import __version__

    assert run(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"hfrecon {__version__}"


# (argv, what the one error line says); every one exits 2 with typer's usage + error message
USAGE_MISTAKES = [
    (["foo"], "No such command"),
    (["process"], "Missing argument"),
    (["process", "x.mcap", "--bogus"], "No such option"),
    (["process", "x.mcap", "--every", "0"], "--every"),
    (["simulate", "m.stl", "--out", "o.mcap", "--trajectory", "bogus"], "--trajectory"),
    (["config", "show", "--set"], "'--set' requires an argument"),  # typer 0.29: no usage line
    (["prior"], "Missing command"),
]

_CHECK = """
import sys
from hfrecon.cli import run
import typer
print("TYPER", typer.__version__, file=sys.stderr)
sys.exit(run(sys.argv[1:]))
"""


def _cli(argv: list[str], typer_path: str | None = None) -> subprocess.CompletedProcess:
    """Run the CLI in a fresh interpreter (optionally with another typer first on the path)."""
    paths = [p for p in (typer_path, str(ROOT), os.environ.get("PYTHONPATH")) if p]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(paths), "COLUMNS": "120"}
    return subprocess.run(
        [sys.executable, "-c", _CHECK, *argv], capture_output=True, text=True, env=env, timeout=120
    )


def _assert_usage_error(proc: subprocess.CompletedProcess, says: str) -> None:
    err = proc.stderr
    assert proc.returncode == 2, err
    assert "Traceback" not in err and "Error" in err and says in err, err
    assert "Usage: hfrecon" in err or "requires an argument" in err, err
    assert len(err.strip().splitlines()) <= 8, err  # usage, hint, the error box


def _typer_bounds() -> tuple[str, str]:
    """The typer range that pyproject.toml declares, as (lowest, upper bound excluded)."""
    text = (ROOT / "pyproject.toml").read_text()
    match = re.search(r'"typer>=([\d.]+),<([\d.]+)"', text)
    assert match, "typer must be declared with a lower and an upper bound"
    return match.group(1), match.group(2)


def _version(v: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", v)[:3])


@pytest.mark.parametrize(("argv", "says"), USAGE_MISTAKES)
def test_usage_mistakes_exit_2_with_typer_message(argv, says, capsys):
    assert run(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and says in err, err
    assert "Usage: hfrecon" in err or "requires an argument" in err, err


def test_no_arguments_prints_help_and_exits_2(capsys):
    assert run([]) == 2
    assert "Commands" in capsys.readouterr().out


def test_installed_typer_is_in_the_declared_range():
    import typer

    low, high = _typer_bounds()
    assert _version(low) <= _version(typer.__version__) < _version(high)


@pytest.fixture(scope="module")
def lowest_typer(tmp_path_factory) -> str:
    """The lowest typer the range allows, installed by pip into a folder of its own (with the
    click pip picks for it). Needs the package index: skipped without it, except under CI."""
    low, _ = _typer_bounds()
    target = tmp_path_factory.mktemp("typer-lowest")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--target", str(target), f"typer=={low}"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    if proc.returncode != 0:
        if os.environ.get("CI"):
            pytest.fail(f"pip could not install typer=={low}: {proc.stderr[-500:]}")
        pytest.skip(f"pip could not install typer=={low} (no package index?)")
    return str(target)


def test_usage_mistakes_on_the_lowest_typer(lowest_typer):
    low, _ = _typer_bounds()
    for argv, says in USAGE_MISTAKES:
        proc = _cli(argv, lowest_typer)
        assert f"TYPER {low}" in proc.stderr
        _assert_usage_error(proc, says)
    proc = _cli([], lowest_typer)
    assert proc.returncode == 2 and "Commands" in proc.stdout


def test_usage_mistakes_on_the_installed_typer():
    for argv, says in USAGE_MISTAKES[:3]:
        _assert_usage_error(_cli(argv), says)


def _help(argv: list[str], typer_path: str | None = None) -> str:
    proc = _cli([*argv, "--help"], typer_path)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


HELP_COMMANDS = [[], ["info"], ["process"], ["simulate"], ["evaluate"], ["config", "show"]]


@pytest.mark.parametrize("argv", HELP_COMMANDS, ids=lambda a: " ".join(a) or "root")
def test_help_has_no_type_noise(argv):
    text = _help(argv)
    for noise in ("<bool>", "list[", "{", "None", "- folder"):
        assert noise not in text, f"{noise!r} in `hfrecon {' '.join(argv)} --help`"


def test_help_says_what_users_need(lowest_typer):
    for typer_path in (None, lowest_typer):
        process = _help(["process"], typer_path)
        assert "runs/<stem>-<time>" in process
        assert "Usage: hfrecon process [OPTIONS] LOG" in process
        simulate = _help(["simulate"], typer_path)
        assert re.search(r"side-pass\|orbit\|\s*lawnmow", simulate), simulate
        assert "keeps its size" in simulate


@pytest.mark.parametrize(("extra", "length"), [([], 3.0), (["--length", "6"], 6.0)])
def test_simulate_keeps_the_mesh_size_unless_length_is_given(tmp_path, extra, length):
    import trimesh

    from hfrecon.config import load_config

    mesh = tmp_path / "box.stl"  # metres: 3 m long, 2 m wide, 1 m high
    trimesh.creation.box(extents=(3.0, 2.0, 1.0)).export(mesh)
    out = tmp_path / "d.mcap"
    args = ["simulate", str(mesh), "--out", str(out), "--beams", "8", "--elevation-samples", "1",
            "--duration", "0.6", "--seabed-size", "20", *extra]  # fmt: skip
    assert run(args) == 0
    size = load_config([out.with_name("d.target.toml")]).target.size
    assert size is not None
    assert size[0] == pytest.approx(length, abs=1e-6)
    assert size[1] == pytest.approx(2.0 * length / 3.0, abs=1e-6)  # scaled as a whole


def test_errors_print_literally_even_with_brackets(tmp_path, capsys):
    # rich reads "[x,y,z]" as a markup tag and would drop it from the message
    log = tmp_path / "dive[x,y,z].mcap"
    assert run(["info", str(log)]) == 1
    err = capsys.readouterr().err
    assert f"error: {log}: no such file" in err.replace("\n", "")


@pytest.mark.parametrize(
    ("signum", "code", "says"),
    [(signal.SIGTERM, 143, "terminated"), (signal.SIGHUP, 129, "terminated"), (None, 130, "")],
)
def test_a_signal_exits_128_plus_its_number(monkeypatch, capsys, signum, code, says):
    # SIGTERM/SIGHUP unwind as hfrecon.atomic.Terminated (a KeyboardInterrupt that click wraps
    # in an Abort); the exit code still tells them apart from Ctrl-C (130)
    from hfrecon.atomic import Terminated
    from hfrecon.io import log_info

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt if signum is None else Terminated(signum)

    monkeypatch.setattr(log_info, "summarise_log", interrupted)
    assert run(["info", str(Path(__file__))]) == code
    assert says in capsys.readouterr().err


def _fails_while_unwinding(interrupt: BaseException):
    """A stand-in for `reconstruct` that, like numba when Ctrl-C lands in a first JIT compile,
    raises its own error while handling the interrupt."""

    def reconstruct(*args, **kwargs):
        try:
            raise interrupt
        except KeyboardInterrupt:
            raise RuntimeError("no compiled object yet") from None

    return reconstruct


@pytest.mark.parametrize(
    ("interrupt", "code", "word"),
    [(KeyboardInterrupt(), 130, "interrupted"), ("term", 143, "terminated")],
)
def test_an_error_raised_while_unwinding_an_interrupt_is_the_interrupt(
    monkeypatch, tmp_path, capsys, interrupt, code, word
):
    import hfrecon.run
    from hfrecon.atomic import Terminated

    stop = Terminated(signal.SIGTERM) if interrupt == "term" else interrupt
    monkeypatch.setattr(hfrecon.run, "reconstruct", _fails_while_unwinding(stop))
    log = tmp_path / "dive.mcap"
    log.write_bytes(b"")
    assert run(["process", str(log), "--out", str(tmp_path / "o")]) == code
    err = capsys.readouterr().err
    assert word in err and "Traceback" not in err


def test_an_error_without_an_interrupt_behind_it_is_not_hidden(monkeypatch, tmp_path):
    import hfrecon.run

    def reconstruct(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(hfrecon.run, "reconstruct", reconstruct)
    log = tmp_path / "dive.mcap"
    log.write_bytes(b"")
    with pytest.raises(RuntimeError, match="a bug"):
        run(["process", str(log), "--out", str(tmp_path / "o")])


def test_python_m_exits_130_after_an_interrupt_caught_in_string_code(tmp_path):
    # a Ctrl-C that lands in code evaluated from a string (dataclasses, namedtuple and numba
    # exec source) and is caught by the CLI made `python -m hfrecon` die of SIGINT (-2), not
    # exit 130: CPython keeps a mark of it until the next string evaluation
    (tmp_path / "interrupted_cli.py").write_text(
        "from hfrecon import cli\n"
        "def run(argv=None):\n"
        "    try:\n"
        "        exec('raise KeyboardInterrupt', {})\n"
        "    except KeyboardInterrupt:\n"
        "        return 130\n"
        "cli.run = run\n"
        "cli.main()\n"
    )
    path = os.pathsep.join([str(tmp_path), str(Path(__file__).parents[1])])
    env = dict(os.environ, PYTHONPATH=path)
    done = subprocess.run([sys.executable, "-m", "interrupted_cli"], env=env, cwd=tmp_path)
    assert done.returncode == 130
