"""The `hfrecon` command line. Thin: it parses, builds, runs and prints; the work lives in the
library. Each command lives in `hfrecon/commands/<name>.py` and imports heavy modules lazily, so
`hfrecon --help` is instant. Library errors (HfreconError) become one line on stderr and exit 1."""

from __future__ import annotations

import importlib
import sys

import typer

from hfrecon.errors import HfreconError

app = typer.Typer(
    name="hfrecon",
    help="Reconstruct underwater targets from sonar logs (Hilbert map + flow shape prior).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_show_locals=False,
    rich_markup_mode="markdown",
)

COMMAND_MODULES = ("info", "config_cmd", "simulate", "process", "evaluate", "prior", "batch")

for _name in COMMAND_MODULES:
    importlib.import_module(f"hfrecon.commands.{_name}").register(app)


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", help="Print the version and exit."),
) -> None:
    if version:
        from hfrecon import __version__

        typer.echo(f"hfrecon {__version__}")
        raise typer.Exit()


def run(argv: list[str] | None = None) -> int:
    """Run the CLI on `argv` and return the exit code (what the console script and tests call)."""
    from hfrecon.commands._common import err_console

    try:
        code = app(args=argv, prog_name="hfrecon", standalone_mode=False)
        if isinstance(code, int) and code:  # typer returns Exit codes here (Ctrl-C -> 130)
            if code == 130:
                err_console.print("[bold red]interrupted[/]")
            return code
    except HfreconError as e:
        err_console.print(f"[bold red]error:[/] {e}", highlight=False, soft_wrap=True)
        return 1
    except typer.Exit as e:
        return int(e.exit_code or 0)
    except typer.Abort:
        err_console.print("[bold red]aborted[/]")
        return 130
    except KeyboardInterrupt:
        err_console.print("[bold red]interrupted[/]")
        return 130
    except Exception as e:  # click usage errors and the like
        import click

        if isinstance(e, click.ClickException):
            e.show()
            return e.exit_code
        raise
    return 0


def main() -> None:
    """Console-script entry point."""
    sys.exit(run())
