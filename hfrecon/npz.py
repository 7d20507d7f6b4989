"""Reading an .npz that may come from anywhere (a truth file, a run's grids, a saved map): no
pickle, and a missing, truncated or foreign file is a one-line InputError, never a traceback.
The one .npz reader; writing is hfrecon.atomic's `write_npz`."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np

from hfrecon.errors import InputError


def read_npz(path: Path, what: str) -> dict[str, np.ndarray]:
    """Every array of `path` by name, in the file's order; `what` names the file in errors."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what} file") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise InputError(f"{path}: not a readable {what} .npz ({e})") from None
