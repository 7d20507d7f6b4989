"""Value types of the config tree: strict scalars (a bool is not a number, a float is not an
int, NaN and inf are refused by the sections), positive 3-vectors, file stems."""

from __future__ import annotations

import json
import math
from typing import Annotated, Any

from pydantic import AfterValidator, BeforeValidator, Field, StrictBool, StrictInt

from hfrecon.fusion import ExpertName


def _number(value: Any) -> Any:
    """Floats take ints but not booleans or strings (`true` is not 1.0, "0.1" is a typo)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"expected a number, got {type(value).__name__} {value!r}")
    return value


# strict scalars: a bool is not a number, a float is not an int; NaN and inf are refused
Float = Annotated[float, BeforeValidator(_number)]
Int = StrictInt
Bool = StrictBool
Vec3 = tuple[Float, Float, Float]
Size3 = tuple[
    Annotated[Float, Field(gt=0)], Annotated[Float, Field(gt=0)], Annotated[Float, Field(gt=0)]
]


def check_stem(name: str) -> str:
    """A file stem: outputs are `<stem>.<kind>` inside the run folder, so no separator, no `..`,
    no leading dot (hidden files), nothing empty."""
    bad = (
        not name
        or name != name.strip()
        or "/" in name
        or "\\" in name
        or "\0" in name
        or name.startswith(".")
        or ".." in name
    )
    if bad:
        raise ValueError(
            f"{name!r} is not a file stem (no path separators, no '..', no leading '.', not empty)"
        )
    return name


def removed_enabled(section: str, data: Any) -> Any:
    """A section's former `enabled` key is refused with what replaces it (not a silent no-op)."""
    if isinstance(data, dict) and "enabled" in data:
        rest = json.dumps([e for e in ("hilbert", "prior", "mirror") if e != section])
        raise ValueError(
            f"{section}.enabled was removed: fusion.experts alone says which experts run, "
            f"e.g. --set 'fusion.experts={rest}'"
        )
    return data


def _nonzero(n: tuple[float, float, float]) -> tuple[float, float, float]:
    if math.hypot(*n) < 1e-9:
        raise ValueError("the mirror plane's normal must not be zero")
    return n


def _matrix(L: list[list[float]]) -> list[list[float]]:
    """A 3x3 length-scale matrix (m^2): symmetric, positive definite."""
    if len(L) != 3 or any(len(row) != 3 for row in L):
        raise ValueError("expected a 3x3 matrix (three rows of three numbers)")
    if any(
        abs(L[i][j] - L[j][i]) > 1e-9 * max(1.0, abs(L[i][j])) for i in range(3) for j in range(i)
    ):
        raise ValueError("the matrix must be symmetric")
    import numpy as np

    if np.linalg.eigvalsh(np.asarray(L, float)).min() <= 0:
        raise ValueError("the matrix must be positive definite")
    return L


def _experts(names: list[str]) -> list[str]:
    from hfrecon.fusion import check_experts

    return check_experts(names)  # the one check (a one-line ConfigError)


Normal3 = Annotated[Vec3, AfterValidator(_nonzero)]
Matrix3 = Annotated[list[list[Float]], AfterValidator(_matrix)]
Experts = Annotated[list[ExpertName], AfterValidator(_experts)]
Stem = Annotated[str, AfterValidator(check_stem)]
