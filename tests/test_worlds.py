"""The registry of worlds (sdcp.world.registry): the built-ins, `sdcp systems`, an unknown or broken
--system, and a third party's world plugged in through the entry-point group sdcp.worlds, run by the
installed `sdcp` without a line of sdcp changed."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from conftest import command
from sdcp.cli import main
from sdcp.errors import InputError
from sdcp.world import World, get_world, names, worlds

SDCP = command("sdcp")


def test_the_registry_lists_both_built_ins() -> None:
    listed = {w.name: w for w in worlds()}
    assert list(listed)[:2] == ["mountain_car", "pendulum"] and names()[:2] == ["mountain_car", "pendulum"]
    for w in listed.values():
        assert isinstance(w, World) and w.description and w.origin == "built-in"
        assert set(w.defaults) == {"collect", "train-controller", "train-perception"}
    assert get_world("pendulum").defaults["collect"]["n"] == 2000
    with pytest.raises(InputError, match=r"unknown system 'nowhere' \(known: mountain_car, pendulum"):
        get_world("nowhere")


def test_sdcp_systems_lists_the_worlds(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["systems"]) == 0
    out = capsys.readouterr().out
    assert "mountain_car  (built-in)" in out and "pendulum  (built-in)" in out and "Pendulum-v1" in out
    with pytest.raises(SystemExit):
        main(["systems", "--help"])
    assert "sdcp.worlds" in capsys.readouterr().out


def test_an_unknown_system_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["collect", "--system", "nowhere", "--out", "/tmp/never.npz"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sdcp: error:") and "mountain_car" in err and "pendulum" in err
    assert "Traceback" not in err


TOY = '''
"""A toy world: x' = x + u on [0, 1], seen as a dot on a 1 x 16 strip, u = 0.5 (0.5 - x_hat)."""
import numpy as np
from sdcp.data import TrajectorySet
from sdcp.errors import InputError
from sdcp.world import CollectPlan, World
from sdcp.world.collect import lockstep

def render(x):
    frames = np.full((len(x), 1, 16), 255, dtype=np.uint8)
    frames[np.arange(len(x)), 0, np.clip(np.round(x * 15).astype(int), 0, 15)] = 0
    return frames

def collect(args):
    lo, hi = args.initial
    if not 0 <= lo <= hi <= 1:
        raise InputError(f"--initial for the toy takes LO HI inside [0, 1], got {lo} {hi}")

    def run(perception):
        x0 = np.random.default_rng(args.seed).uniform(lo, hi, (args.n, 1))
        perceive = lambda x: render(x[:, 0]).argmin(axis=2)[:, 0] / 15.0
        states, est, u, lengths = lockstep(x0, args.steps, perceive, lambda e, x: 0.5 * (0.5 - e), lambda x, u: x + u[:, None])
        return TrajectorySet(states, est, u, lengths, {"variables": ["x"], "measured": [{"name": "y", "expr": "x"}]})

    return CollectPlan(inputs=[], run=run, summary=lambda t: f"{t.n} toy trajectories")

WORLD = World("toy", "a dot on a strip, pulled to the middle", {"collect": {"n": 5, "steps": 4, "initial": [0.0, 1.0]}}, collect=collect)
'''


def plugin(tmp: Path, module: str = TOY, name: str = "toy") -> dict[str, str]:
    """A third party's installed world: its package and its dist-info on PYTHONPATH."""
    (tmp / "toyworld").mkdir()
    (tmp / "toyworld" / "__init__.py").write_text(textwrap.dedent(module))
    info = tmp / "toyworld-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toyworld\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[sdcp.worlds]\n{name} = toyworld:WORLD\n")
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp), os.environ.get("PYTHONPATH", "")])}


def sdcp(args: list[str], env: dict[str, str], cwd: Path) -> subprocess.CompletedProcess:
    exe = [SDCP] if SDCP else [sys.executable, "-m", "sdcp"]
    return subprocess.run([*exe, *args], env=env, cwd=cwd, capture_output=True, text=True, timeout=120)


def test_a_third_party_world_plugs_in_by_entry_point(tmp_path: Path) -> None:
    env = plugin(tmp_path)
    p = sdcp(["systems"], env, tmp_path)
    assert p.returncode == 0, p.stderr
    assert "toy  (toyworld 0.1)" in p.stdout and "a dot on a strip" in p.stdout and "mountain_car  (built-in)" in p.stdout
    assert "toy" in sdcp(["collect", "--help"], env, tmp_path).stdout
    p = sdcp(["collect", "--system", "toy", "--out", "toy.npz"], env, tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "wrote toy.npz: 5 toy trajectories"
    from sdcp.data import load

    t = load(tmp_path / "toy.npz")
    assert t.states.shape == (5, 5, 1) and np.allclose(t.controls, 0.5 * (0.5 - t.estimates[:, :-1]))
    # the toy's own check, an option only other worlds have, a command it has no hook for: one line each
    for args, words in ((["collect", "--system", "toy", "--initial", "2", "3", "--out", "x.npz"], "inside [0, 1]"),
                        (["collect", "--system", "toy", "--blur", "0.1", "--out", "x.npz"], "--blur does not apply to --system toy"),
                        (["train-controller", "--system", "toy"], "has no train-controller")):
        p = sdcp(args, env, tmp_path)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and words in p.stderr, p.stderr


def test_a_broken_world_breaks_nothing_else(tmp_path: Path) -> None:
    env = plugin(tmp_path, "import no_such_module_anywhere\n", name="broken")
    p = sdcp(["--help"], env, tmp_path)
    assert p.returncode == 0 and not p.stderr
    p = sdcp(["systems"], env, tmp_path)
    assert p.returncode == 0 and "pendulum  (built-in)" in p.stdout
    assert p.stderr.count("\n") == 1 and "broken" in p.stderr and "no_such_module_anywhere" in p.stderr
    p = sdcp(["collect", "--system", "broken", "--out", "x.npz"], env, tmp_path)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "cannot be loaded" in p.stderr and "Traceback" not in p.stderr
    p = sdcp(["collect", "--n", "2", "--steps", "2", "--blur", "-1", "--out", "x.npz"], env, tmp_path)  # the built-ins as before
    assert p.returncode == 2 and "--blur" in p.stderr and "broken" not in p.stderr


def test_a_built_in_name_is_not_taken(monkeypatch: pytest.MonkeyPatch) -> None:
    from importlib.metadata import EntryPoint

    from sdcp.world import registry

    monkeypatch.setattr(registry, "_entry_points", lambda: [EntryPoint("pendulum", "elsewhere:WORLD", registry.GROUP)])
    errors: list[str] = []
    assert [w.name for w in worlds(errors)] == ["mountain_car", "pendulum"] and get_world("pendulum").origin == "built-in"
    assert len(errors) == 1 and "elsewhere:WORLD" in errors[0] and "a built-in world has that name" in errors[0]
