"""Issue 16 fusion study: two `hfrecon batch` campaigns of the suite compared dive by dive from
their eval.json (the fused map: F, cell F, ROC-AUC, unseen recall, occluded FP cells).

    python3 -m scripts.fusion_study.e2e BASE_RUNS OTHER_RUNS [OTHER_RUNS ...]

Each OTHER_RUNS folder (several: one campaign split over batches) is searched for each dive."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

KEYS = ("f", "cell_f", "auc", "unseen_recall", "occluded_fp")


def numbers(path: Path) -> dict[str, float]:
    m = json.loads(path.read_text())["methods"]["fused"]
    return {
        "f": m["surface"]["fscore"], "cell_f": m["cell"]["fscore"],
        "auc": m["occupancy"]["roc_auc"], "unseen_recall": m["surface"]["unseen"]["recall"] or 0.0,
        "occluded_fp": m["occluded"]["fp_cells"],
    }  # fmt: skip


def main(argv: list[str]) -> None:
    base, others = Path(argv[0]), [Path(a) for a in argv[1:]]
    rows = []
    for ev in sorted(base.glob("*/*.eval.json")):
        stem = ev.parent.name
        hit = next((o / stem / f"{stem}.eval.json" for o in others
                    if (o / stem / f"{stem}.eval.json").exists()), None)  # fmt: skip
        if hit is not None:
            rows.append((stem, numbers(ev), numbers(hit)))
    print("| dive | " + " | ".join(f"{k} base / other" for k in KEYS) + " |")
    print("|---|" + "---|" * len(KEYS))
    for stem, a, b in rows:
        cells = [f"{a[k]:.4f} / {b[k]:.4f}" if k != "occluded_fp" else f"{a[k]} / {b[k]}"
                 for k in KEYS]  # fmt: skip
        print(f"| {stem} | " + " | ".join(cells) + " |")
    if rows:
        mean = [f"{np.mean([r[1][k] for r in rows]):.4f} / {np.mean([r[2][k] for r in rows]):.4f}"
                for k in KEYS]  # fmt: skip
        print(f"| mean of {len(rows)} | " + " | ".join(mean) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
