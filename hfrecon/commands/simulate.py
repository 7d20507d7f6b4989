"""`hfrecon simulate`: a forward-looking-sonar dive past a target mesh, written as a ROS 2 MCAP with
its ground truth (`.truth.npz`) and a-priori target preset (`.target.toml`). One option per field
of `hfrecon.sim.params.SimParams`, generated from it so the defaults live in one place."""

from __future__ import annotations

import enum
import inspect
import shlex
from pathlib import Path
from typing import Any, Literal, Optional, cast, get_args, get_origin

import typer

from hfrecon.sim.params import SimParams


def _choices(name: str, values: tuple[str, ...]) -> type[enum.Enum]:
    """A str Enum of a Literal's values: typer lists its choices in the help and checks them."""
    members = {v: v for v in values}
    return cast("type[enum.Enum]", enum.Enum(name.title().replace("_", ""), members, type=str))


def _option_type(name: str, annotation: Any) -> Any:
    """typer cannot take Literal or `X | None`: map them to an Enum / Optional[X]."""
    args = tuple(a for a in get_args(annotation) if a is not type(None))
    if get_origin(annotation) is Literal:
        return _choices(name, args)
    if type(None) in get_args(annotation):
        inner = args[0]
        if get_origin(inner) is Literal:
            return Optional[_choices(name, get_args(inner))]  # noqa: UP045
        return Optional[inner]  # noqa: UP045
    return annotation


def _sim_parameters() -> list[inspect.Parameter]:
    params = []
    for name, info in SimParams.model_fields.items():
        flag = "--" + name.replace("_", "-")
        default = info.default
        annotation = _option_type(name, info.annotation)
        if annotation is bool:
            flag = f"{flag}/--no-{name.replace('_', '-')}"
        if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
            default = annotation(default)
        option = typer.Option(default, flag, help=info.description or "", show_default=True)
        params.append(
            inspect.Parameter(
                name, inspect.Parameter.KEYWORD_ONLY, default=option, annotation=annotation
            )
        )
    return params


def simulate(**kwargs) -> None:
    """Simulate a sonar dive past TARGET_MESH (.ac, .obj, .ply, .stl, ...) and write OUT
    (.mcap) plus OUT's .truth.npz and .target.toml beside it. The mesh keeps its size (units
    taken as metres) unless --length scales it."""
    from pydantic import ValidationError

    from hfrecon.commands._common import console, results_table
    from hfrecon.errors import ConfigError
    from hfrecon.sim.dive import simulate_dive

    mesh, out, force = kwargs.pop("target_mesh"), kwargs.pop("out"), kwargs.pop("force")
    attribution = kwargs.pop("attribution")
    images = _image_model(kwargs)
    values = {k: v.value if isinstance(v, enum.Enum) else v for k, v in kwargs.items()}
    try:
        params = SimParams.model_validate(values)
    except ValidationError as e:  # one line
        first = e.errors()[0]
        where = ".".join(str(x) for x in first["loc"])
        raise ConfigError(f"--{where.replace('_', '-')}: {first['msg']}") from None
    command = _command_line(mesh, out, params)
    if images is not None:
        command += " --images" + "".join(
            f" --image-{k.replace('_', '-')} {v}" for k, v in _image_options(images).items()
        )
    s = simulate_dive(
        mesh, params, out, force=force, command=command, attribution=attribution, images=images
    )
    rows = [
        ("log", str(s.mcap)),
        ("truth", str(s.truth)),
        ("target preset", str(s.target_toml)),
        ("frames", f"{s.frames} ({s.duration_s:.1f} s at {params.rate:g} Hz)"),
        ("points", f"{s.points} ({s.target_points} on the target, {s.outliers} outliers)"),
        ("surface seen", f"{s.seen_fraction:.1%} (radius {params.seen_radius:g} m)"),
    ]
    if images is not None:
        rows.append(("FLS images", f"/sonar/image ({images.pixel_type}, {params.beams} beams)"))
    console.print(results_table("simulated dive", rows))


def _image_options(model) -> dict[str, object]:
    """The image options that differ from their defaults."""
    from hfrecon.sim.fls import ImageModel

    base = ImageModel()
    names = ("pixel_type", "range_resolution")
    return {n: getattr(model, n) for n in names if getattr(model, n) != getattr(base, n)}


def _image_model(kwargs: dict):
    """Pop the image options; the ImageModel when --images is given, else None."""
    from hfrecon.sim.fls import ImageModel

    on = kwargs.pop("images")
    pixel = kwargs.pop("image_pixel_type")
    res = kwargs.pop("image_range_resolution")
    if not on:
        return None
    from hfrecon.errors import ConfigError

    if not res > 0:
        raise ConfigError(f"--image-range-resolution {res}: must be > 0")
    return ImageModel(range_resolution=res, pixel_type=pixel.value)


def _command_line(mesh: Path, out: Path, params: SimParams) -> str:
    """The `hfrecon simulate` command that reproduces this run (non-default options only)."""
    words = ["hfrecon", "simulate", str(mesh), "--out", str(out)]
    defaults = SimParams.model_validate({})
    for name in SimParams.model_fields:
        value, default = getattr(params, name), getattr(defaults, name)
        if value == default:
            continue
        flag = "--" + name.replace("_", "-")
        if isinstance(value, bool):
            words.append(flag if value else f"--no-{name.replace('_', '-')}")
        elif isinstance(value, tuple):
            words += [flag, *(f"{v:g}" for v in value)]
        else:
            words += [flag, f"{value:g}" if isinstance(value, float) else str(value)]
    return shlex.join(words)


def _image_parameters() -> list[inspect.Parameter]:
    """--images and the image options; their defaults are ImageModel's (hfrecon.sim.fls)."""
    from hfrecon.sim.fls import PIXEL_TYPES, ImageModel

    base = ImageModel()
    pixel = _choices("pixel_type", PIXEL_TYPES)
    opts = [
        ("images", bool, False, "--images/--no-images", "Also write each ping as an FLS image "
         "(marine_acoustic_msgs/msg/ProjectedSonarImage on /sonar/image)."),
        ("image_pixel_type", pixel, pixel(base.pixel_type), "--image-pixel-type",
         "Pixel type of the images."),
        ("image_range_resolution", float, base.range_resolution, "--image-range-resolution",
         "Range-bin size of the images, m."),
    ]  # fmt: skip
    return [
        inspect.Parameter(
            name,
            inspect.Parameter.KEYWORD_ONLY,
            default=typer.Option(default, flag, help=doc, show_default=True),
            annotation=ann,
        )
        for name, ann, default, flag, doc in opts
    ]


def register(app: typer.Typer) -> None:
    """Add this module's command(s) to the app."""
    head = [
        inspect.Parameter(
            "target_mesh",
            inspect.Parameter.POSITIONAL_OR_KEYWORD,
            default=typer.Argument(
                ...,
                help="Target mesh file (.ac, or anything trimesh reads), or a primitive "
                "target: ship-hull, box-structure.",
            ),
            annotation=Path,
        ),
        inspect.Parameter(
            "out",
            inspect.Parameter.KEYWORD_ONLY,
            default=typer.Option(..., "--out", "-o", help="Output log (.mcap)."),
            annotation=Path,
        ),
        inspect.Parameter(
            "force",
            inspect.Parameter.KEYWORD_ONLY,
            default=typer.Option(False, "--force", help="Overwrite existing outputs."),
            annotation=bool,
        ),
        inspect.Parameter(
            "attribution",
            inspect.Parameter.KEYWORD_ONLY,
            default=typer.Option(
                None,
                "--attribution",
                help="Licence/author line stored with the log; "
                "FlightGear meshes get theirs automatically.",
            ),
            annotation=Optional[str],  # noqa: UP045
        ),
    ]
    params = head + _image_parameters() + _sim_parameters()
    simulate.__signature__ = inspect.Signature(params)
    simulate.__annotations__ = {p.name: p.annotation for p in params}
    app.command("simulate")(simulate)
