"""sdcp: state-dependent conformal perception bounds and Taylor-model reachability.

The pipeline (see docs/architecture.md): a world makes trajectories of perception errors
(`sdcp.mountain_car`, `sdcp.data`), statistics turn them into bounds (`sdcp.conformal`), and the C++
engine proves reachable sets under those bounds (`sdcp.verify`, `sdcp._core`).
"""

__version__ = "0.1.0"


class _CoreNotHere:
    """Last on sys.meta_path: when no finder has `sdcp._core`, say why instead of a bare
    ModuleNotFoundError. The usual cause: Python imported the source folder `sdcp/` of a checkout
    (the current directory comes first on sys.path) where a non-editable install put the compiled
    module elsewhere."""

    @staticmethod
    def find_spec(fullname: str, path: object = None, target: object = None) -> None:
        if fullname != __name__ + "._core":
            return None
        import os

        here = os.path.dirname(os.path.abspath(__file__))
        raise ModuleNotFoundError(
            f"sdcp._core, the compiled engine, is not in {here}: Python imported the sdcp source folder there, which shadows "
            "the installed package (the current directory comes first on sys.path). Run from another folder, or install "
            "editable (pip install -e .) to use the source tree.", name=fullname)


def _install_core_hint() -> None:
    import sys

    if not any(isinstance(f, type) and f.__name__ == "_CoreNotHere" for f in sys.meta_path):
        sys.meta_path.append(_CoreNotHere)  # type: ignore[arg-type]


_install_core_hint()

