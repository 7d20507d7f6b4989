"""The 2 m target box at the origin of tiny.mcap's scene, at 0.2 m cells: the `--set` lines that
the pipeline, sink and prior tests run on (each test adds its own)."""

TINY_SCENE = [
    "target.center=[0, 0, 0]",
    "target.size=[2.0, 2.0, 2.0]",
    "workspace.resolution=0.2",
    "workspace.margin=0.2",
    "workspace.scene_padding=1.0",
    "prior.min_points=50",
]
