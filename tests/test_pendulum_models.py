"""The shipped pendulum models: the angle CNN's errors per region, the controller's property with the
CNN in the loop (clean and blurred), `collect --system pendulum` and its trajectory file."""

import numpy as np
import pytest

from sdcp.cli import main
from sdcp.data import load
from sdcp.errors import InputError
from sdcp.world import shipped
from sdcp.world.controller import load_controller
from sdcp.pendulum.collect import EXPOSURE, collect
from sdcp.pendulum.dynamics import step
from sdcp.pendulum.perception import load_perception, motion_blur_input
from sdcp.pendulum.train_controller import THETA_MAX, check_property
from sdcp.pendulum.train_perception import region_errors


@pytest.fixture(scope="module")
def models():
    return load_controller(shipped.controller_path("pendulum")), load_perception()


def test_shipped_lookup():
    assert shipped.controller_path("pendulum").name == "pendulum_controller.yml"
    assert shipped.perception_path((64, 64), "pendulum").name == "pendulum_perception_64x64.npz"
    assert shipped.controller_path().name == "controller.yml"  # Mountain Car's unchanged
    with pytest.raises(InputError, match="unknown system"):
        shipped.controller_path("cartpole")
    names = {m["name"] for m in shipped.shipped_models()}
    assert {"pendulum_controller.yml", "pendulum_perception_64x64.npz", "controller.yml"} <= names


def test_cnn_errors_depend_on_the_angular_velocity(models):
    _, cnn = models
    clean = region_errors(cnn, 0.0, per_box=50)
    blur = region_errors(cnn, EXPOSURE, per_box=50)
    assert max(r["max"] for r in clean) < 0.05  # 64 x 64 frames: angle steps of about 0.02 rad
    still = np.mean([r["mean"] for r in blur if r["theta_dot"] == [-0.5, 0.5]])
    fast = np.mean([r["mean"] for r in blur if abs(r["theta_dot"][0]) == 3.0 or abs(r["theta_dot"][1]) == 3.0])
    assert fast > 3 * still  # the smear grows with |theta_dot|


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
@pytest.mark.parametrize("exposure", [0.0, EXPOSURE])
def test_controller_property(models, exposure):
    ctrl, cnn = models
    chk = check_property(ctrl, cnn, exposure, grid=(21, 16))
    assert chk.holds(), chk
    assert chk.max_theta <= THETA_MAX and chk.max_error > 0


@pytest.mark.slow
@pytest.mark.parametrize("exposure", [0.0, EXPOSURE, 2 * EXPOSURE])
def test_controller_property_fine_grid(models, exposure):
    ctrl, cnn = models
    assert check_property(ctrl, cnn, exposure).holds()  # 41 x 31 starts, 100 steps


def test_collect_is_consistent_and_saves(tmp_path, models):
    ctrl, cnn = models
    t = collect(12, steps=15, seed=3, controller=ctrl, perception=cnn, progress=False)
    assert t.variables == ("theta", "theta_dot") and t.measured == ({"name": "y", "expr": "theta"},)
    assert t.domain("theta_dot") == (-8.0, 8.0) and t.meta["blur"] == {"exposure": EXPOSURE, "samples": 5}
    assert t.states.shape == (12, 16, 2) and t.estimates.shape == (12, 16) and t.controls.shape == (12, 15)
    assert (np.abs(t.states[:, 0, 0]) <= 0.2).all() and (np.abs(t.states[:, 0, 1]) <= 0.3).all()
    s = t.states
    assert np.array_equal(t.controls, ctrl(t.estimates[:, :-1], s[:, :-1, 1]))
    nxt = step(s[:, :-1, 0], s[:, :-1, 1], t.controls)
    assert np.array_equal(nxt[0], s[:, 1:, 0]) and np.array_equal(nxt[1], s[:, 1:, 1])
    k = 7
    assert np.array_equal(t.estimates[:, k], cnn.predict(motion_blur_input(s[:, k, 0], s[:, k, 1], EXPOSURE)))
    path = tmp_path / "t.npz"
    t.save(path)
    back = load(path)
    assert np.array_equal(back.states, t.states) and back.meta["perception"]["sha256"] == cnn.identity


def test_cli_collect(tmp_path, capsys):
    out = tmp_path / "p.npz"
    assert main(["collect", "--system", "pendulum", "--n", "4", "--steps", "3", "--initial", "-0.1", "0.1", "0", "0.2", "--blur", "0", "--out", str(out)]) == 0
    t = load(out)
    assert t.n == 4 and t.horizon == 3 and t.meta["blur"]["exposure"] == 0.0 and (np.abs(t.states[:, 0, 0]) <= 0.1).all()
    assert "4 trajectories" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["--initial", "0", "1"], "4 numbers"),
    (["--initial", "0.1", "-0.1", "0", "0"], "empty"),
    (["--initial", "0", "4", "0", "0"], "domain"),
    (["--resolution", "64", "32"], "square"),
    (["--resolution", "32", "32"], "no shipped pendulum CNN"),
    (["--semantics", "paper"], "does not apply"),
    (["--figure", "f.png"], "does not apply"),
])
def test_cli_bad_input(tmp_path, capsys, argv, message):
    out = tmp_path / "never.npz"
    assert main(["collect", "--system", "pendulum", "--n", "2", "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sdcp: error:") and message in err and err.count("\n") == 1
    assert not out.exists()


def test_cli_mountain_car_refuses_pendulum_options(capsys):
    assert main(["collect", "--blur-samples", "3", "--out", "/tmp/never.npz"]) == 2
    assert "does not apply to --system mountain_car" in capsys.readouterr().err


def test_cnn_files_are_not_confused(capsys):
    with pytest.raises(InputError, match="not a pendulum angle CNN"):
        load_perception(shipped.perception_path())  # Mountain Car's
    assert main(["collect", "--system", "pendulum", "--n", "2", "--perception", str(shipped.perception_path()), "--out", "/tmp/never.npz"]) == 2
    assert main(["collect", "--n", "2", "--perception", str(shipped.perception_path((64, 64), "pendulum")), "--out", "/tmp/never.npz"]) == 2
    assert capsys.readouterr().err.count("sdcp: error:") == 2
