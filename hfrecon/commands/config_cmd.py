"""`hfrecon config show`: print the resolved pipeline configuration."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from hfrecon.commands._common import PipelineOpt, SetOpt, console, resolve_config


def register(app: typer.Typer) -> None:
    config_app = typer.Typer(help="Inspect the pipeline configuration.", no_args_is_help=True)

    @config_app.command("show")
    def show(
        pipeline: list[Path] = PipelineOpt,
        set_: list[str] = SetOpt,
        describe: bool = typer.Option(False, "--describe", help="Print each field's description."),
    ) -> None:
        """Print the resolved config (defaults + --pipeline files + --set overrides) as TOML."""
        from hfrecon.config import describe_fields, to_toml

        cfg = resolve_config(pipeline, set_)
        if describe:
            for key, text in describe_fields(cfg):
                console.print(f"[bold cyan]{key}[/]: {escape(text)}", highlight=False)
        else:
            console.print(to_toml(cfg), highlight=False, markup=False, end="")

    app.add_typer(config_app, name="config")
