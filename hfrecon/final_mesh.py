"""The final result's target mesh made ahead (issue 18, the tail after the final P_g).

The grid files' sink meshes the target (`Mesher.target`: the surface between the target mask's
cells) from the final grid, the one in its tie order (`fusion.order_ties`), once it has the
final result: after the order, which is the longest step of the final meshing (it runs beside
the scene's mesh, `pipeline_overlap.mesh_and_order`). The order leaves every cell within
`tie_order.TIE_KEEP` (1) cell of a cell above 0.5 as it is and only lowers cells below 0.5
(`fusion.tie_break`), so with a mesh level above 0.5 no cube that marching cubes can cross
has a changed corner: the target mesh of the grid before the order is the same, bit for bit,
as that of the ordered grid (the scene's mesh is made before the order already). So it is
made beside the order, after the scene's mesh, and `TargetMeshes.target` hands it to the sink
for the ordered grid (or the grid itself); for any other grid, lattice or mask it meshes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from hfrecon.meshing import LEVEL_EPS, Mesher

if TYPE_CHECKING:
    from hfrecon.types import GridSpec, Mesh


@dataclass(frozen=True, kw_only=True)
class TargetMeshes(Mesher):
    """The run's Mesher for the grid files' sink: `target` hands out the final target mesh
    made ahead (`make`) for its grid and the grids declared the same mesh (`same_mesh`)."""

    made: list = field(default_factory=list, compare=False)  # [[grids], spec, mask, mesh]

    def tie_safe(self) -> bool:
        """Whether the tie order leaves this mesher's meshes unchanged: a level above 0.5."""
        from hfrecon import tie_order

        return self.level + LEVEL_EPS > 0.5 and tie_order.TIE_KEEP >= 1

    def make(self, grid: np.ndarray, spec: GridSpec, mask: np.ndarray) -> Mesh:
        """The target mesh of `grid` (`Mesher.target`), kept for `target`."""
        mesh = Mesher.target(self, grid, spec, mask)
        self.made[:] = [[grid], spec, np.asarray(mask, bool), mesh]
        return mesh

    def same_mesh(self, grid: np.ndarray, ordered: np.ndarray) -> None:
        """`ordered` is `grid` in its tie order (`fusion.order_ties`): its target mesh is the
        one made of `grid` when `tie_safe` (else nothing is kept for it)."""
        if self.made and any(g is grid for g in self.made[0]) and self.tie_safe():
            self.made[0].append(ordered)

    def target(self, grid: np.ndarray, spec: GridSpec, mask: np.ndarray) -> Mesh:
        """`Mesher.target(grid, spec, mask)`: the mesh made ahead when it is of this very grid
        (or its tie order), lattice and mask."""
        made = self.made
        if made and any(g is grid for g in made[0]) and _same(made[1], spec):
            if np.array_equal(made[2], np.asarray(mask, bool)):
                return made[3]
        return Mesher.target(self, grid, spec, mask)


def _same(a: GridSpec, b: GridSpec) -> bool:
    return (
        tuple(a.shape) == tuple(b.shape)
        and float(a.resolution) == float(b.resolution)
        and np.array_equal(np.asarray(a.origin, np.float64), np.asarray(b.origin, np.float64))
    )


def for_files(pipe) -> TargetMeshes:
    """The grid files' mesher of `pipe` (a ReconPipeline), whose final meshing makes the target
    mesh ahead (`pipe._target_meshes`)."""
    fields = {f.name: getattr(pipe.mesher, f.name) for f in dataclasses.fields(Mesher)}
    meshes = pipe._target_meshes = TargetMeshes(**fields)
    return meshes
