"""The registry of worlds: what `--system NAME` of collect, train-controller and train-perception names.

What: `World` (a world's name, one line about it, its per-command option defaults and its hooks),
  the plans its hooks return (`CollectPlan`, `ControllerPlan`, `PerceptionPlan`: what to check, run
  and report; sdcp.world.commands does the rest), `names()`, `worlds()`, `get_world(name)`.
Where worlds come from: the built-ins (BUILT_IN: Mountain Car, the pendulum), then every entry point
  of the group `sdcp.worlds` of an installed distribution (`[project.entry-points."sdcp.worlds"]
  toy = "toyworld:WORLD"`), each loading to a World; docs/worlds.md. A built-in's name is not taken
  over. An entry point is loaded only when its world is used (`names()` reads no module), so one that
  fails to load breaks no other command; using it, or `sdcp systems`, says why in one line.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from ..errors import InputError

GROUP = "sdcp.worlds"
DEFAULT = "mountain_car"  # --system's default
BUILT_IN = {"mountain_car": "sdcp.mountain_car.world:WORLD", "pendulum": "sdcp.pendulum.world:WORLD"}
Inputs = list[tuple[str, Any]]  # (flag, path) of the files a command reads (checked before it runs)


@dataclass(frozen=True)
class CollectPlan:
    """A world's `sdcp collect`: `run(perception)` -> TrajectorySet, where perception is --perception
    (None: the world's default) or, with --device, the CNN `load_perception` read, moved there."""

    inputs: Inputs
    run: Callable[[Any], Any]
    summary: Callable[[Any], str]  # of the trajectories, after "wrote OUT: "
    load_perception: Callable[[str], Any] | None = None  # needed for --device
    figure: Callable[[Any, str], None] | None = None  # --figure PATH (a world without one refuses it in its defaults)


@dataclass(frozen=True)
class ControllerPlan:
    """A world's `sdcp train-controller`: `train()` -> (Controller, card) (InputError when the trained
    controller fails the world's property); the kit adds sha256, command and seconds to the card."""

    inputs: Inputs
    train: Callable[[], tuple[Any, dict]]
    summary: Callable[[dict], str]  # of the finished card, after "wrote OUT"


@dataclass(frozen=True)
class PerceptionPlan:
    """A world's `sdcp train-perception`: `train(**options, device=, progress=)` -> (CNN, card), here or
    as one Ray task (sdcp.world.training.train_where); `blank()` an untrained CNN of the architecture
    (built once the memory is checked)."""

    out: str  # the default --out
    blank: Callable[[], Any]
    train: Callable[..., tuple[Any, dict]]
    options: dict[str, Any]
    memory: tuple[int, str]  # bytes the training holds, and what they are for (sdcp.resources.check_memory)
    command: str  # recorded in the card
    summary: Callable[[dict], str]  # of the card, after "wrote OUT "


Hook = Callable[[argparse.Namespace], Any]


@dataclass(frozen=True)
class World:
    """One world. `defaults[command]` ("collect", "train-controller", "train-perception") are the
    options of that command that apply to this world, with their defaults (an option another world
    has and this one lacks is refused); each hook checks the world's own options (InputError) and
    returns its plan. A world without a hook refuses that command."""

    name: str
    description: str
    defaults: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    collect: Callable[[argparse.Namespace], CollectPlan] | None = None
    train_controller: Callable[[argparse.Namespace], ControllerPlan] | None = None
    train_perception: Callable[[argparse.Namespace], PerceptionPlan] | None = None
    origin: str = "built-in"  # or the distribution that registered it

    def hook(self, command: str) -> Hook:
        h = getattr(self, command.replace("-", "_"))
        if h is None:
            raise InputError(f"the world {self.name} has no {command} (its World gives no hook for it)")
        return h


def _entry_points() -> list[EntryPoint]:
    return sorted(entry_points(group=GROUP), key=lambda e: e.name)


def _origin(ep: EntryPoint) -> str:
    dist = getattr(ep, "dist", None)
    return f"{dist.name} {dist.version}" if dist is not None else ep.value


def _sources() -> dict[str, tuple[str, EntryPoint | None]]:
    """name -> (module:attribute, its entry point or None for a built-in), built-ins first."""
    found: dict[str, tuple[str, EntryPoint | None]] = {k: (v, None) for k, v in BUILT_IN.items()}
    for ep in _entry_points():
        found.setdefault(ep.name, (ep.value, ep))
    return found


def names() -> list[str]:
    """Every world's name, without loading any: the built-ins, then the entry points."""
    return list(_sources())


def _load(name: str, value: str, ep: EntryPoint | None) -> World:
    origin = "built-in" if ep is None else _origin(ep)
    try:
        if ep is None:
            module, _, attr = value.partition(":")
            obj = getattr(importlib.import_module(module), attr)
        else:
            obj = ep.load()
    except Exception as e:  # a third party's module: whatever it raises, one line
        raise InputError(f"the world {name} ({origin}, {value}) cannot be loaded: {type(e).__name__}: {e}") from None
    if not isinstance(obj, World):
        raise InputError(f"the world {name} ({origin}, {value}) is a {type(obj).__name__}, not an sdcp.world.World")
    if obj.name != name:
        raise InputError(f"the world registered as {name} ({origin}, {value}) calls itself {obj.name!r}")
    return obj if ep is None else replace(obj, origin=origin)


def get_world(name: str) -> World:
    """The world called `name`; InputError (one line) when there is none or it cannot be loaded."""
    sources = _sources()
    if name not in sources:
        raise InputError(f"unknown system {name!r} (known: {', '.join(sources)})")
    return _load(name, *sources[name])


def worlds(errors: list[str] | None = None) -> list[World]:
    """Every world that loads, built-ins first; why each other one did not is appended to `errors`."""
    out = []
    if errors is not None:
        errors += [f"the world {ep.name} ({_origin(ep)}, {ep.value}) is not used: a built-in world has that name"
                   for ep in _entry_points() if ep.name in BUILT_IN]
    for name, (value, ep) in _sources().items():
        try:
            out.append(_load(name, value, ep))
        except InputError as e:
            if errors is not None:
                errors.append(str(e))
    return out
