"""The shipped models and the version, as an installed package finds them: the lookup in this
(editable) install, `sdcp models`, the version in every output, and (slow) the same from a built
wheel unpacked outside the source tree."""

from __future__ import annotations

import json
import subprocess
import sys
import sysconfig
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

import sdcp
from sdcp import _core
from sdcp.cli import main
from sdcp.conformal import Bounds
from sdcp.data import load
from sdcp.mountain_car import DEFAULT_RESOLUTION, load_controller, load_perception
from sdcp.world import shipped

ROOT = Path(__file__).resolve().parents[1]
CHECKOUT_MODELS = ROOT / "models"


def test_editable_install_finds_the_checkouts_models() -> None:
    if not Path(sdcp.__file__).resolve().is_relative_to(ROOT):
        pytest.skip("sdcp is not imported from this checkout (not an editable install)")
    assert shipped.models_dir().resolve() == CHECKOUT_MODELS.resolve()
    assert shipped.controller_path().is_file() and shipped.perception_path().is_file()


def test_shipped_models_load_and_match_their_cards() -> None:
    ctrl = load_controller()  # the default is the shipped file
    assert Path(ctrl.source) == shipped.controller_path()
    card = json.loads(shipped.controller_path().with_suffix(".json").read_text())
    assert ctrl.sha256 == card["sha256"]
    cnn = load_perception()
    assert (cnn.arch.height, cnn.arch.width) == DEFAULT_RESOLUTION
    listed = {m["name"]: m for m in shipped.shipped_models()}
    assert set(listed) == {"controller.yml", f"perception_{DEFAULT_RESOLUTION[0]}x{DEFAULT_RESOLUTION[1]}.npz",
                           "pendulum_controller.yml", "pendulum_perception_64x64.npz"}
    # the hash `sdcp models` prints is the one trajectory metadata records
    assert listed["controller.yml"]["sha256"] == ctrl.sha256
    assert listed[shipped.perception_path().name]["sha256"] == cnn.identity
    # the pendulum's, found by the same lookup
    from sdcp.pendulum.perception import load_perception as load_angle_cnn

    pend = load_controller(shipped.controller_path("pendulum"))
    assert pend.sha256 == json.loads(shipped.controller_path("pendulum").with_suffix(".json").read_text())["sha256"]
    assert listed["pendulum_controller.yml"]["sha256"] == pend.sha256
    assert listed["pendulum_perception_64x64.npz"]["sha256"] == load_angle_cnn().identity


def test_sdcp_models_lists_names_and_hashes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["models"]) == 0
    out = capsys.readouterr().out
    for m in shipped.shipped_models():
        assert f"{m['name']}  sha256 {m['sha256']}" in out and m["path"] in out


def test_version_is_one_value_everywhere(capsys: pytest.CaptureFixture[str]) -> None:
    assert metadata.version("sdcp") == sdcp.__version__
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.strip() == f"sdcp {sdcp.__version__}"
    problem = {"format": "sdcp-problem/1", "variables": ["x"], "initial": {"mode": "m", "box": {"x": [0, 1]}},
               "steps": 1, "modes": {"m": {"update": [{"assign": "x", "expr": "x + 1"}]}}}
    assert json.loads(_core.verify(json.dumps(problem)))["sdcp_version"] == sdcp.__version__


def test_bounds_file_says_which_version_wrote_it(tmp_path: Path) -> None:
    b = Bounds("region", [0.01, 0.02], 0.05, edges=[-1.2, -0.5, 0.6])
    assert b.to_json()["sdcp_version"] == sdcp.__version__
    old = dict(b.to_json(), sdcp_version="0.0.1")  # re-saving an old file records the writer, not the old version
    assert Bounds.from_json(old).to_json()["sdcp_version"] == sdcp.__version__


@pytest.mark.slow
def test_wheel_carries_the_models_and_runs_outside_the_tree(tmp_path: Path) -> None:
    """Build the wheel (its own build folder), unpack it as a site folder and run from an empty
    folder: the lookup must find the wheel's copy, and `sdcp collect` must work with its defaults."""
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels),
                    f"-Cbuild-dir={tmp_path / 'build'}", str(ROOT)], check=True, timeout=1200)
    (wheel,) = wheels.glob("sdcp-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        z.extractall(site)
    for m in ("controller.yml", "controller.json", "perception_62x93.npz", "perception_62x93.json",
              "pendulum_controller.yml", "pendulum_controller.json", "pendulum_perception_64x64.npz", "pendulum_perception_64x64.json"):
        assert f"sdcp/models/{m}" in names
        assert (site / "sdcp" / "models" / m).read_bytes() == (CHECKOUT_MODELS / m).read_bytes()
    assert not [n for n in names if n.startswith(("build/", ".venv/")) or "__pycache__" in n]
    empty = tmp_path / "empty"
    empty.mkdir()
    # -S: no .pth files, so this environment's editable-install hook cannot redirect `import sdcp`
    # to the checkout; its site-packages still provide numpy and torch.
    env = {"PYTHONPATH": f"{site}:{sysconfig.get_paths()['purelib']}", "PATH": "/usr/bin:/bin", "MPLBACKEND": "Agg"}
    python = [sys.executable, "-S"]
    probe = "import sdcp, sdcp._core; from sdcp.world import shipped; print(sdcp.__file__); print(shipped.models_dir())"
    out = subprocess.run([*python, "-c", probe], cwd=empty, env=env, capture_output=True, text=True, check=True).stdout.split()
    assert len(out) == 2 and all(Path(p).resolve().is_relative_to(site.resolve()) for p in out), out
    r = subprocess.run([*python, "-m", "sdcp", "collect", "--n", "4", "--steps", "5", "--out", "t.npz"],
                       cwd=empty, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    meta = load(empty / "t.npz").meta
    assert meta["controller"]["path"].startswith(str(site)) and meta["sdcp_version"] == sdcp.__version__


@pytest.mark.parametrize("option", ["--controller", "--perception"])
def test_reproduce_model_overrides_are_used(option: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """reproduce takes each model from its option (a missing file is the proof that it is read),
    and a wrong file fails in one line before any output exists."""
    out = tmp_path / "run"
    assert main(["reproduce", "--quick", option, str(tmp_path / "missing.file"), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("sdcp: error: ") and "missing.file" in err[0]
    assert not out.exists()


def test_verify_defaults_to_the_shipped_controller_and_records_the_version(tmp_path: Path) -> None:
    bounds = tmp_path / "BOUNDS.json"
    Bounds("region", [0.01, 0.02], 0.05, edges=[-1.2, -0.5, 0.6]).save(bounds)
    common = ["verify", "--bounds", str(bounds), "--initial", "-0.51", "-0.49", "--subsets", "2", "--steps", "10"]
    assert main([*common, "--out", str(tmp_path / "default.json")]) == 0
    assert main([*common, "--controller", str(shipped.controller_path()), "--out", str(tmp_path / "explicit.json")]) == 0
    default, explicit = (json.loads((tmp_path / f"{n}.json").read_text()) for n in ("default", "explicit"))
    assert default["sdcp_version"] == sdcp.__version__ and default["format"] == "sdcp-result/1"
    assert [s["hull"] for s in default["steps"]] == [s["hull"] for s in explicit["steps"]]
