"""Clouds against images of the same dives (issue 19): two `hfrecon batch` campaign folders of
the same logs, one run on the point clouds and one on the FLS images (`--set
input.points_topic=/sonar/image`), side by side: the fused map's F-score, ROC-AUC and unseen
recall per dive and their means, and the run's wall and CPU seconds per ping (per message read
on the measurement topic: a ping, or a cloud), then the images' front-end counts per ping.

    python3 scripts/fls_compare.py CLOUDS_FOLDER IMAGES_FOLDER [--method fused]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def scores(folder: Path, method: str) -> dict[str, dict[str, float]]:
    out = {}
    for ev in sorted(folder.glob("*/*.eval.json")):
        d = json.loads(ev.read_text())
        m = d["methods"][method]
        s = json.loads(ev.with_name(ev.name.replace(".eval.json", ".summary.json")).read_text())
        src = s["input"]["source"]
        pings = src.get("clouds") or s["counts"]["frames"]  # messages read on the topic
        fls = src.get("fls") or {}
        out[ev.parent.name] = {
            "F": m["surface"]["fscore"],
            "AUC": m["occupancy"]["roc_auc"],
            "recall unseen": m["surface"]["unseen"]["recall"],
            "wall ms/ping": 1e3 * s["wall_s"] / pings,
            "cpu ms/ping": 1e3 * s["cpu_s"] / pings,
            **{f"fls {k}": float(v) for k, v in fls.items() if isinstance(v, int | float)},
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("clouds", type=Path)
    ap.add_argument("images", type=Path)
    ap.add_argument("--method", default="fused")
    a = ap.parse_args()
    c, i = scores(a.clouds, a.method), scores(a.images, a.method)
    runs = [r for r in c if r in i]
    keys = ["F", "AUC", "recall unseen", "wall ms/ping", "cpu ms/ping"]
    head = " | ".join(f"{k} clouds | {k} images" for k in keys)
    print(f"| dive | {head} |")
    print("|---" * (1 + 2 * len(keys)) + "|")

    def row(name: str, cv: dict, iv: dict) -> None:
        cells = []
        for k in keys:
            if k not in cv:
                cells += ["-", "-"]
                continue
            fmt = "{:.0f}" if "ms" in k else "{:.3f}"
            cells += [fmt.format(cv[k]), fmt.format(iv[k])]
        print(f"| {name} | " + " | ".join(cells) + " |")

    for r in runs:
        row(r, c[r], i[r])
    mean = {k: sum(c[r][k] for r in runs) / len(runs) for k in keys}
    mean_i = {k: sum(i[r][k] for r in runs) / len(runs) for k in keys}
    row(f"mean ({len(runs)})", mean, mean_i)
    worst = {k: min(c[r][k] for r in runs) for k in keys[:3]}
    worst_i = {k: min(i[r][k] for r in runs) for k in keys[:3]}
    row("worst", worst, worst_i)
    counts = [k for k in i[runs[0]] if k.startswith("fls ") and k != "fls pings"] if runs else []
    if counts:
        pings = sum(i[r]["fls pings"] for r in runs)
        per = ", ".join(f"{k[4:]} {sum(i[r][k] for r in runs) / pings:.2f}" for k in counts)
        print(f"\nimages, front end per ping over the {len(runs)} dives: {per}")


if __name__ == "__main__":
    main()
