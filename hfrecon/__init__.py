"""hfrecon: underwater target reconstruction from sonar logs.

An online Hilbert occupancy map fused with a PointFlow-compatible normalizing-flow shape prior
(Surve et al., "Normalizing flow-based Hilbert mapping for 3D reconstruction using imaging sonar").
"""

__version__ = "0.1.0"
