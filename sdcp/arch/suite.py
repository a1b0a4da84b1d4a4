"""The suite manifest (`sdcp-arch-suite/1`): which instances exist and what the SYSTEM.json leaves
to the run (the initial set, the horizon, a first split, the two coordinates a figure draws).

The networks are not the project's: each SYSTEM.json names its network by file name, and the file
is looked up in the folder given by `--networks DIR` (a missing one is named, with that folder).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..io import interval, number, read_json

FORMAT = "sdcp-arch-suite/1"
_KEYS = {"benchmark", "instance", "system", "initial", "horizon", "split", "plot"}


@dataclass(frozen=True)
class Instance:
    benchmark: str
    instance: str
    system_path: Path
    initial: dict[str, tuple[float, float]]
    horizon: float
    plot: tuple[str, str]
    split: dict[str, int] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.benchmark}/{self.instance}"

    def network_name(self) -> str:
        """The controller's file name as the SYSTEM.json writes it."""
        obj = read_json(self.system_path, "system file", exact=True)
        net = obj.get("controller", {}).get("network") if isinstance(obj, dict) and isinstance(obj.get("controller"), dict) else None
        if not isinstance(net, str):
            raise InputError(f"system file {self.system_path}: controller.network must name a network file (found in --networks DIR)")
        return net

    def load(self, networks: Path) -> Any:
        """The System with its network read from `networks` (the SYSTEM.json names the file)."""
        from ..system import System

        name = self.network_name()
        path = networks / Path(name).name
        if not path.is_file():
            raise InputError(f"{self.key}: network file {name!r} not found in --networks {networks}")
        return System.load(self.system_path, controller=path)


def default_suite() -> Path:
    """examples/arch/suite.json of the checkout this package runs from (absent in a wheel)."""
    return Path(__file__).resolve().parents[2] / "examples" / "arch" / "suite.json"


def load_suite(path: Path) -> list[Instance]:
    obj = read_json(path, "suite file", exact=True)
    what = f"suite file {path}"
    if not isinstance(obj, dict) or obj.get("format") != FORMAT or not isinstance(obj.get("instances"), list):
        raise InputError(f"{what}: expected {{\"format\": {FORMAT!r}, \"instances\": [...]}}")
    out, seen = [], set()
    for i, e in enumerate(obj["instances"]):
        where = f"{what}: instances[{i}]"
        if not isinstance(e, dict) or not {"benchmark", "instance", "system", "initial", "horizon", "plot"} <= set(e) or not set(e) <= _KEYS:
            raise InputError(f"{where} must have benchmark, instance, system, initial, horizon, plot (optional: split)")
        if not all(isinstance(e[k], str) and e[k] for k in ("benchmark", "instance", "system")):
            raise InputError(f"{where}: benchmark, instance and system must be non-empty strings")
        if not isinstance(e["initial"], dict) or not e["initial"]:
            raise InputError(f"{where}.initial must be {{variable: [lo, hi]}}")
        initial = {v: interval(b, f"{where}.initial.{v}", exact=True, point=True) for v, b in e["initial"].items()}
        horizon = number(e["horizon"], f"{where}.horizon", exact=True)
        if not horizon > 0:
            raise InputError(f"{where}.horizon must be a positive time, got {horizon!r}")
        plot = e["plot"]
        if not (isinstance(plot, list) and len(plot) == 2 and all(isinstance(p, str) for p in plot)):
            raise InputError(f"{where}.plot must be two names (state variables or \"time\")")
        split = e.get("split", {})
        if not isinstance(split, dict) or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 1 for k in split.values()):
            raise InputError(f"{where}.split must be {{variable: positive integer}}")
        inst = Instance(e["benchmark"], e["instance"], (Path(path).parent / e["system"]), initial, horizon, (plot[0], plot[1]), dict(split))
        if inst.key in seen:
            raise InputError(f"{where}: {inst.key} is listed twice")
        seen.add(inst.key)
        out.append(inst)
    return out


def select(instances: list[Instance], names: list[str] | None) -> list[Instance]:
    """The instances of the named benchmarks (a benchmark name, or BENCHMARK/INSTANCE), in suite order."""
    if not names:
        return instances
    known = {i.benchmark.lower() for i in instances} | {i.key.lower() for i in instances}
    for n in names:
        if n.lower() not in known:
            raise InputError(f"unknown benchmark {n!r} (known: {', '.join(sorted({i.benchmark for i in instances}))}; "
                             f"or BENCHMARK/INSTANCE: {', '.join(i.key for i in instances)})")
    wanted = {n.lower() for n in names}
    return [i for i in instances if i.benchmark.lower() in wanted or i.key.lower() in wanted]

