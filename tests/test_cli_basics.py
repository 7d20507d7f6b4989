import subprocess
import sys

from hfrecon.cli import run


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
