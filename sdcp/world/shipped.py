"""The shipped models: the controller and perception CNN files that the default run uses.

What: `models_dir()`, `controller_path(system)`, `perception_path(resolution, system)`, `system_path(name)`,
`shipped_models()`. Every world finds its shipped files here (`system`: the world's name in the
registry, sdcp.world.registry).
Files: Mountain Car's are `controller.yml` and `perception_HxW.npz`; every other system's carry its
name as a prefix (`pendulum_controller.yml`, `pendulum_perception_64x64.npz`), each with a JSON card;
SYSTEM.json files are `NAME.system.json`.
Where: the checkout's top-level `models/` is the source of truth; pyproject.toml maps it to the
package data folder `sdcp/models/` (wheel.packages), so a wheel carries it and an editable install
serves the checkout's folder under the same name. This module is the only one that looks for it.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import InputError


def models_dir() -> Path:
    """The folder of the shipped models (package data `sdcp/models`, via importlib.resources)."""
    return Path(str(resources.files("sdcp") / "models"))


def _prefix(system: str) -> str:
    from .registry import names

    known = names()
    if system not in known:
        raise InputError(f"unknown system {system!r} (known: {', '.join(known)})")
    return "" if system == "mountain_car" else f"{system}_"  # the first world's files came before the others


def controller_path(system: str = "mountain_car") -> Path:
    """The project's own controller of a system (Verisig YAML)."""
    return models_dir() / f"{_prefix(system)}controller.yml"


def perception_path(resolution: tuple[int, int] | None = None, system: str = "mountain_car") -> Path:
    """The shipped CNN of a system for a resolution (H, W; default: the world's, its train-perception
    --resolution); it may not exist for others."""
    if resolution is None:
        from .registry import get_world

        resolution = get_world(system).defaults["train-perception"]["resolution"]
    h, w = resolution
    return models_dir() / f"{_prefix(system)}perception_{h}x{w}.npz"


def system_path(name: str = "mountain_car") -> Path:
    """A shipped SYSTEM.json (docs/system-format.md): mountain_car, mountain_car_paper, pendulum."""
    return models_dir() / f"{name}.system.json"


def shipped_models() -> list[dict[str, Any]]:
    """Every shipped model file with its sha256 (the hash that trajectory metadata records) and
    the `what` line of the JSON card beside it."""
    out = []
    for path in sorted(p for p in models_dir().iterdir() if p.suffix in (".yml", ".npz")):
        card = path.with_suffix(".json")
        what = json.loads(card.read_text(encoding="utf-8")).get("what", "") if card.is_file() else ""
        out.append({"name": path.name, "path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "what": what})
    return out
