"""The `hfrecon` command line. Thin: it parses, builds, runs and prints; the work lives in the
library. Each command lives in `hfrecon/commands/<name>.py` and imports heavy modules lazily, so
`hfrecon --help` is instant. Library errors (HfreconError) become one line on stderr and exit 1;
usage mistakes get typer's usage + error message and exit 2."""

from __future__ import annotations

import importlib
import signal
import sys
from types import MethodType
from typing import Any

import typer
from rich.markup import escape

from hfrecon.errors import HfreconError

app = typer.Typer(
    name="hfrecon",
    help="Reconstruct underwater targets from sonar logs (Hilbert map + flow shape prior).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode="rich",
)

COMMAND_MODULES = (
    "info",
    "config_cmd",
    "simulate",
    "process",
    "evaluate",
    "prior",
    "batch",
    "target",
)

for _name in COMMAND_MODULES:
    importlib.import_module(f"hfrecon.commands.{_name}").register(app)


def _print_version(value: bool) -> None:
    if value:
        from hfrecon import __version__

        typer.echo(f"hfrecon {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_print_version,
        is_eager=True,  # before the group asks for a command
        help="Print the version and exit.",
    ),
) -> None:
    """Reconstruct underwater targets from sonar logs (Hilbert map + flow shape prior)."""


def _usage_pieces(command: Any, ctx: Any) -> list[str]:
    """The usage line with arguments as LOG / [LOG] / LOG... (typer 0.29 writes {log})."""
    pieces = [command.options_metavar] if command.options_metavar else []
    for param in command.get_params(ctx):
        if param.param_type_name != "argument":
            pieces += param.get_usage_pieces(ctx)
            continue
        name = param.metavar or param.name.upper()
        name = name if param.required else f"[{name}]"
        pieces.append(name + ("..." if param.nargs != 1 else ""))
    return pieces


def _tidy_help(command: Any) -> Any:
    """Help the same way on every typer the range allows: a flag shows no `<bool>` type, an
    argument reads LOG in the usage line."""
    plain_get_params = command.get_params

    def get_params(ctx: Any) -> list:
        params = plain_get_params(ctx)
        for param in params:
            if getattr(param, "is_flag", False) and param.metavar is None:
                param.metavar = ""
        return params

    command.get_params = get_params
    if hasattr(command, "commands"):
        for sub in command.commands.values():
            _tidy_help(sub)
    else:
        command.collect_usage_pieces = MethodType(_usage_pieces, command)
    return command


def _usage_error_class() -> type[Exception]:
    """The ClickException that this typer raises: typer >= 0.24 bundles its own click, older ones
    use the `click` distribution, so the class is found through typer rather than imported."""
    return sys.modules[typer.BadParameter.__module__].ClickException


def _show_usage_error(e: Exception) -> None:
    """typer's own rendering (a rich panel) where it has one, else click's plain one."""
    try:
        from typer.rich_utils import rich_format_error

        rich_format_error(e)  # type: ignore[arg-type]
    except ImportError:
        e.show()  # type: ignore[attr-defined]


def _signal_exits(command: Any) -> Any:
    """Exit 128 + the signal for SIGTERM/SIGHUP (hfrecon.atomic.Terminated carries `signum`),
    as a shell reports a process those signals end; typer turns any other KeyboardInterrupt
    (Ctrl-C) into 130 itself, and would turn these into 130 too."""
    plain_invoke = command.invoke

    def invoke(ctx: Any) -> Any:
        try:
            return plain_invoke(ctx)
        except KeyboardInterrupt as e:
            signum = getattr(e, "signum", None)  # no import: `--help` stays light
            if signum is None:
                raise
            raise typer.Exit(128 + int(signum)) from e

    command.invoke = invoke
    return command


def _interrupt_behind(e: BaseException) -> KeyboardInterrupt | None:
    """The interrupt (Ctrl-C, or hfrecon.atomic.Terminated for SIGTERM/SIGHUP) that `e` was
    raised while handling, if any: the chain of `__context__`/`__cause__` is followed."""
    seen: set[int] = set()
    link: BaseException | None = e
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return link
        seen.add(id(link))
        link = link.__cause__ or link.__context__
    return None


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on `argv` and return the exit code (what the console script and tests call)."""
    from hfrecon.commands._common import err_console

    args = sys.argv[1:] if argv is None else list(argv)
    command = _signal_exits(_tidy_help(typer.main.get_command(app)))
    if not args:  # the help, but as a usage mistake (click < 8.2 would exit 0 here)
        command.main(args=["--help"], prog_name="hfrecon", standalone_mode=False)
        return 2
    usage_error = _usage_error_class()
    try:
        code = command.main(args=args, prog_name="hfrecon", standalone_mode=False)
        if isinstance(code, int) and code:  # typer returns Exit codes here (Ctrl-C -> 130)
            if code == 130:
                err_console.print("[bold red]interrupted[/]")
            elif code in (128 + signal.SIGTERM, 128 + signal.SIGHUP):
                err_console.print("[bold red]terminated[/]")
            return code
    except HfreconError as e:
        # escaped: the message is text, and rich would take "[x,y,z]" in it for markup
        err_console.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False, soft_wrap=True)
        return 1
    except typer.Exit as e:
        return int(e.exit_code or 0)
    except typer.Abort:
        err_console.print("[bold red]aborted[/]")
        return 130
    except KeyboardInterrupt:
        err_console.print("[bold red]interrupted[/]")
        return 130
    except usage_error as e:
        _show_usage_error(e)
        return int(getattr(e, "exit_code", 2))
    except Exception as e:
        stop = _interrupt_behind(e)
        if stop is None:
            raise
        # a library turned the interrupt into its own error while unwinding (numba does when
        # Ctrl-C lands in a first JIT compile): it is still the interrupt, and the run is undone
        signum = int(getattr(stop, "signum", signal.SIGINT))
        err_console.print(
            "[bold red]interrupted[/]" if signum == signal.SIGINT else "[bold red]terminated[/]"
        )
        return 128 + signum
    return 0


def main() -> None:
    """Console-script (and `python -m hfrecon`) entry point."""
    code = run()
    # CPython marks a KeyboardInterrupt that leaves code evaluated from a string (`exec` of
    # source, as dataclasses, namedtuple and numba do while a run imports or compiles) as
    # unhandled even when it is caught later, and `python -m` then ends the process by SIGINT
    # (-2) instead of exiting with our code. Every string evaluation first clears that mark.
    exec("pass")
    exit_now(code)


def exit_now(code: int) -> None:
    """End the process with `code` without the interpreter's teardown. After a run that
    teardown frees torch's, numba's and the SDKs' modules and objects one by one (0.9-1.0 s
    of the side pass's `process` at load 2, more under load), and nothing of it reaches a
    file: every output is closed and under its final name before `run` returns. The exit
    handlers still run (atexit: logging's flush, temporary folders, a coverage tool's data)
    and the standard streams are flushed. The interpreter's own exit is kept where it does
    more than free: a non-daemon thread still running (it waits for it), or a stream that
    cannot be flushed (a closed pipe: Python's own message and code)."""
    import atexit
    import os
    import threading

    me = threading.current_thread()
    if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not me):
        sys.exit(code)
    if not _flushed():
        sys.exit(code)
    atexit._run_exitfuncs()
    if not _flushed():
        sys.exit(code)
    os._exit(code)


def _flushed() -> bool:
    try:
        for stream in (sys.stdout, sys.stderr):
            if stream is not None:
                stream.flush()
    except (OSError, ValueError):  # a closed pipe or stream
        return False
    return True
