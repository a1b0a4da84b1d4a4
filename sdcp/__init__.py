"""sdcp: state-dependent conformal perception bounds and Taylor-model reachability.

The pipeline (see docs/architecture.md): a world makes trajectories of perception errors
(`sdcp.mountain_car`, `sdcp.data`), statistics turn them into bounds (`sdcp.conformal`), and the C++
engine proves reachable sets under those bounds (`sdcp.verify`, `sdcp._core`).
"""

__version__ = "0.1.0"
