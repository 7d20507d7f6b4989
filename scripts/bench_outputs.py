"""Issue 18: the output frames' work (count expert, pass tally, fusion, ridge, marching cubes,
the final tie order and the files sink's meshes and npz) replayed on the inputs a real run
gave it, step by step, with the same-bytes check against what the run itself produced.

    # 1. capture: run the default on a log, save every output frame's expert grids and tallies
    nice python3 scripts/bench_outputs.py capture --log sample_logs/side_pass.mcap --dir work/cap
    # 2. replay (this tree), or A B A B against a revision's code in this process
    nice python3 scripts/bench_outputs.py replay --dir work/cap --baseline REV --repeat 3

`capture` runs `hfrecon process`'s pipeline (viewer sinks on, so every output frame is made;
threads off, so each frame's jobs run at it) and pickles, for each output frame whose grids were
computed (`ReconPipeline._mesh`): the lattice, the experts' grids, the hit and pass tallies, the
seen range, the prior's weight and the run's own outputs (surface grid, mesh, the final tie
order). `replay` rebuilds the workspace and the tallies from them and runs the steps of the
output path with this tree's modules (and, with `--baseline REV`, with REV's versions of the
hfrecon files that differ, `scripts/code_swap.py`), printing each step's seconds and
whether every output has the run's bytes.
"""

from __future__ import annotations

import argparse
import hashlib
import pickle
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


def _config(log: Path, sets: list[str]):
    from hfrecon.config import load_config

    return load_config([ROOT / "pipelines/default.toml", log.with_suffix(".target.toml")], sets)


def capture(log: Path, folder: Path, sets: list[str]) -> None:
    import tempfile

    from hfrecon.pipeline import ReconPipeline
    from hfrecon.run import reconstruct

    cfg = _config(log, [*sets, "output.threads=false"])  # inline: each job at its frame
    folder.mkdir(parents=True, exist_ok=True)
    mesh_job = ReconPipeline._mesh
    calls = []

    def capture_mesh(self, result, t, final, spec, key, *, state, grids=None, fused=None,
                     plan=None):  # fmt: skip
        computed = grids is not None
        if grids is not None:  # the expert grids as fused (the mesh job adds "fused" to them)
            known = {"hilbert", *(n for n in ("mirror", "counts") if n in grids)}
            known |= {"prior"} if state is not None else set()
            experts = {k: v.copy() for k, v in grids.items() if k != "counts"}
            counts = grids.get("counts")
        mesh_job(self, result, t, final, spec, key, state=state, grids=grids, fused=fused,
                 plan=plan)  # fmt: skip
        if not computed:  # the last frame's outputs reused
            return
        hc = self.hit_counts
        rec = dict(
            index=len(calls),
            final=final,
            spec=(np.asarray(result.grid.origin), result.grid.resolution, result.grid.shape),
            seen=self.workspace._seen,
            grids=experts,
            known=sorted(known),
            weight=float(getattr(state, "weight", 1.0)),
            hits=None if hc is None else hc._hits.copy(),
            passes=None if hc is None or hc.passes is None else hc.passes._passes.copy(),
            ref=dict(
                counts=counts,
                surface=self._outputs[1]["fused"],
                lifted=self._outputs[3] if final else None,  # the blind-cell prior's (or None)
                written=result.grids["fused"],
                verts=result.mesh.vertices,
                faces=result.mesh.faces,
            ),
        )
        (folder / f"{len(calls):02d}.pkl").write_bytes(pickle.dumps(rec, protocol=5))
        calls.append(len(calls))

    ReconPipeline._mesh = capture_mesh
    with tempfile.TemporaryDirectory() as tmp:
        s = reconstruct(log, cfg, Path(tmp) / "run", force=True).summary
        files = {p.name: _sha(p.read_bytes()) for p in (Path(tmp) / "run").iterdir()}
    (folder / "run.pkl").write_bytes(pickle.dumps(dict(log=str(log), sets=sets, files=files)))
    print(f"{log.name}: {len(calls)} output computations captured, wall {s['wall_s']:.1f} s")


def _sha(data) -> str:
    if isinstance(data, np.ndarray):
        data = np.ascontiguousarray(data).tobytes()
    return hashlib.sha256(data).hexdigest()[:12]


def replay(folder: Path) -> tuple[dict[str, float], dict[str, str]]:
    """One pass over the captured frames with the modules as they are now: (seconds per step,
    sha per output) ; the shas of the run's own outputs are checked by the caller."""
    from hfrecon import counts, fusion
    from hfrecon.atomic import npz_bytes
    from hfrecon.geometry import TargetFrame
    from hfrecon.meshing import Mesher, crop_faces, vertex_normals
    from hfrecon.mirror import reflection
    from hfrecon.types import GridSpec
    from hfrecon.workspace import Workspace

    run = pickle.loads((folder / "run.pkl").read_bytes())
    cfg = _config(Path(run["log"]), run["sets"])
    t = cfg.target
    target = TargetFrame.from_pose(t.center, t.rpy_deg, t.size)
    ws = Workspace.from_config(target, cfg.workspace)
    plane = reflection(target, np.asarray(t.symmetry_normal), t.symmetry_offset)
    hc = counts.tallies(ws, plane, (cfg.fusion.free_pass_cells, cfg.fusion.free_pass_stop))
    rule = fusion.rule_from_config(cfg.fusion)
    mesher = Mesher.from_config(cfg.meshing)
    secs: dict[str, float] = {}
    shas: dict[str, str] = {}
    clock = time.perf_counter

    def timed(name, call, *args, **kwargs):
        t0 = clock()
        out = call(*args, **kwargs)
        secs[name] = secs.get(name, 0.0) + clock() - t0
        return out

    def scene_cut(mesh):
        inside = ws.target.inside(mesh.vertices, ws.margin)
        return crop_faces(mesh, np.asarray(~inside[mesh.faces].all(axis=1), bool))

    for path in sorted(folder.glob("[0-9]*.pkl")):
        rec = pickle.loads(path.read_bytes())
        i = rec["index"]
        spec = GridSpec(rec["spec"][0], rec["spec"][1], rec["spec"][2])
        ws._seen = rec["seen"]
        grids = dict(rec["grids"])
        hc._hits[...] = rec["hits"]
        if hc.passes is not None:
            hc.passes._passes[...] = rec["passes"]
        hits = timed("counts", hc.counts, spec)
        grids["counts"] = timed("counts", fusion.count_expert, hits, cfg.fusion.count_scale)
        shas[f"{i}.counts"] = _sha(grids["counts"])
        free = timed("free", hc.free, spec)
        mask = timed("mask", ws.target_mask, spec)
        experts = [e for e in cfg.fusion.experts if e in rec["known"] or e == "counts"]
        fused = timed("fuse", fusion.fuse, grids, mask, rule, experts,
                      prior_weight=rec["weight"], free=free)  # fmt: skip
        if rec["ref"].get("lifted") is not None:  # the final blind-cell step: not replayed
            fused = rec["ref"]["lifted"]
        surface = timed("ridge", mesher.surface_grid, fused, mask)
        shas[f"{i}.surface"] = _sha(surface)
        mesh = timed("mesh", mesher, surface, spec)
        shas[f"{i}.verts"], shas[f"{i}.faces"] = _sha(mesh.vertices), _sha(mesh.faces)
        if not rec["final"]:
            continue
        written = timed("ties", fusion.order_ties, rule, surface, grids, mask)
        shas[f"{i}.written"] = _sha(written)
        tmesh = timed("target_mesh", mesher.target, written, spec, mask)
        shas[f"{i}.target_faces"] = _sha(tmesh.faces)
        scene = timed("scene_cut", scene_cut, mesh)
        shas[f"{i}.scene_faces"] = _sha(scene.faces)
        normals = timed("normals", vertex_normals, tmesh)
        shas[f"{i}.normals"] = _sha(normals)
        arrays = {n: np.asarray(g, np.float32) for n, g in (grids | {"fused": written}).items()}
        blob = timed("npz", npz_bytes, arrays)
        shas[f"{i}.npz_grids"] = _sha(blob)
    secs["total"] = sum(secs.values())
    return secs, shas


def reference_shas(folder: Path) -> dict[str, str]:
    out = {}
    for path in sorted(folder.glob("[0-9]*.pkl")):
        rec = pickle.loads(path.read_bytes())
        i, ref = rec["index"], rec["ref"]
        out[f"{i}.counts"] = _sha(ref["counts"])
        out[f"{i}.surface"] = _sha(ref["surface"])
        out[f"{i}.verts"], out[f"{i}.faces"] = _sha(ref["verts"]), _sha(ref["faces"])
        if rec["final"]:
            out[f"{i}.written"] = _sha(ref["written"])
    return out


def main() -> None:
    from code_swap import changed_files, swapped

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("what", choices=["capture", "replay"])
    ap.add_argument("--log", type=Path, default=ROOT / "sample_logs/side_pass.mcap")
    ap.add_argument("--dir", type=Path, required=True)
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE (capture)")
    ap.add_argument("--baseline", metavar="REV", help="A B A B: REV's hfrecon files first")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    if args.what == "capture":
        capture(args.log, args.dir, args.set)
        return
    ref = reference_shas(args.dir)
    variants = {"this tree": None} if not args.baseline else {args.baseline: args.baseline,
                                                             "this tree": None}  # fmt: skip
    files = changed_files(args.baseline) if args.baseline else []
    if args.baseline:
        print(f"swapped for {args.baseline}: {', '.join(files) or 'nothing'}")
    best: dict[str, dict[str, float]] = {}
    npz: dict[str, str] = {}
    for _ in range(args.repeat):
        for label, rev in variants.items():
            with swapped(rev, files):
                secs, shas = replay(args.dir)
            bad = [k for k, v in ref.items() if shas.get(k) != v]
            same = "same bytes as the run" if not bad else f"DIFFER: {', '.join(bad)}"
            print(f"{label}: {secs['total']:.2f} s, {same}", flush=True)
            b = best.setdefault(label, secs)
            for k, v in secs.items():
                b[k] = min(b.get(k, v), v)
            best[label] = b
            npz[label] = shas.get(max((k for k in shas if k.endswith("npz_grids")), default=""), "")
    steps = list(next(iter(best.values())))
    print("best of each (s): " + " | ".join(["step"] + list(best)))
    base = next(iter(best.values()))
    for k in steps:
        row = [f"{best[v].get(k, 0.0):.3f}" for v in best]
        ratio = best[list(best)[-1]].get(k, 0.0) / base[k] if base.get(k) else float("nan")
        print(f"  {k:12s} " + "  ".join(row) + (f"  x{ratio:.2f}" if len(best) > 1 else ""))
    if len(best) > 1:
        print("npz grids bytes: " + ("same" if len(set(npz.values())) == 1 else f"DIFFER {npz}"))


if __name__ == "__main__":
    main()
