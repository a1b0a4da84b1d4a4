"""Collected trajectories: consistent with the dynamics and the controller, format, meta, bad input."""

import json

import numpy as np
import pytest

from sdcp.data import load
from sdcp.errors import InputError
from sdcp.mountain_car import load_controller, step
from sdcp.mountain_car.perception import Architecture, PerceptionCNN, default_perception_path

torch = pytest.importorskip("torch")


def _check_consistent(trajs, ctrl, semantics="simulator"):
    for j in range(trajs.n):
        L = int(trajs.lengths[j])
        s, e, u = trajs.states[j], trajs.estimates[j], trajs.controls[j]
        assert np.isfinite(s[: L + 1]).all() and np.isfinite(e[: L + 1]).all() and np.isfinite(u[:L]).all()
        # every control is the controller applied to (estimate, TRUE velocity)
        np.testing.assert_allclose(u[:L], ctrl(e[:L], s[:L, 1]), rtol=0, atol=1e-12)
        # every step satisfies the dynamics with the stored control
        p1, v1 = step(s[:L, 0], s[:L, 1], u[:L], semantics)
        np.testing.assert_allclose(p1, s[1 : L + 1, 0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(v1, s[1 : L + 1, 1], rtol=0, atol=1e-12)
        # a trajectory shorter than the horizon ended at the goal, and not before
        assert (s[:L, 0] < 0.45).all()
        if L < trajs.horizon:
            assert s[L, 0] >= 0.45


@pytest.fixture(scope="module")
def tiny_cnn():
    torch.manual_seed(0)
    return PerceptionCNN(Architecture.at(40, 60))


def test_collect_tiny_is_consistent_and_saves(tmp_path, tiny_cnn):
    from sdcp.mountain_car.collect import collect

    tr = collect(12, blur=0.005, steps=25, seed=3, perception=tiny_cnn, progress=False)
    ctrl = load_controller()
    _check_consistent(tr, ctrl)
    assert tr.meta["resolution"] == [40, 60] and tr.meta["seed"] == 3 and tr.meta["semantics"] == "simulator"
    assert tr.meta["controller"]["sha256"] == ctrl.sha256
    tr.save(tmp_path / "t.npz")
    back = load(tmp_path / "t.npz")
    assert np.array_equal(back.states, tr.states, equal_nan=True) and back.meta == json.loads(json.dumps(tr.meta))
    again = collect(12, blur=0.005, steps=25, seed=3, perception=tiny_cnn, progress=False)
    assert np.array_equal(again.estimates, tr.estimates, equal_nan=True)  # seeded and deterministic


def test_collect_paper_semantics(tiny_cnn):
    from sdcp.mountain_car.collect import collect

    tr = collect(5, steps=10, perception=tiny_cnn, semantics="paper", progress=False)
    _check_consistent(tr, load_controller(), "paper")


@pytest.mark.skipif(not default_perception_path().exists(), reason="no shipped perception CNN in models/")
def test_shipped_pipeline_reaches_the_goal():
    from sdcp.mountain_car.collect import collect

    tr = collect(16, steps=90, seed=1, progress=False)
    _check_consistent(tr, load_controller())
    assert (tr.lengths < 90).all()  # perception under blur is good enough for the controller
    L = tr.lengths[0]
    assert np.isfinite(tr.estimates[0, L]) and np.isnan(tr.estimates[0, L + 1 :]).all()


def test_bad_input(tiny_cnn):
    from sdcp.mountain_car.collect import collect

    with pytest.raises(InputError, match="empty"):
        collect(3, initial=(-0.45, -0.55), perception=tiny_cnn, progress=False)
    with pytest.raises(InputError, match="finite"):
        collect(3, initial=(np.nan, -0.45), perception=tiny_cnn, progress=False)
    with pytest.raises(InputError, match="does not match"):
        collect(3, resolution=(60, 90), perception=tiny_cnn, progress=False)
    with pytest.raises(InputError, match="blur"):
        collect(3, blur=-1, perception=tiny_cnn, progress=False)


def test_cli_bad_input(capsys):
    from sdcp.cli import main

    assert main(["collect", "--n", "2", "--initial", "-0.4", "-0.5", "--out", "/tmp/never.npz"]) == 2
    assert "empty" in capsys.readouterr().err


def test_motion_blur_zero_is_todays_collect_bit_for_bit(tiny_cnn):
    from sdcp.mountain_car.collect import collect

    args = dict(blur=0.005, steps=25, seed=3, perception=tiny_cnn, progress=False)
    today, zero, blurred = collect(12, **args), collect(12, motion_blur=0.0, **args), collect(12, motion_blur=1.0, **args)
    for name in ("states", "estimates", "controls", "lengths"):
        assert np.array_equal(getattr(today, name), getattr(zero, name), equal_nan=True), name
        assert getattr(blurred, name).shape == getattr(today, name).shape, name
    assert not np.array_equal(today.estimates, blurred.estimates, equal_nan=True)  # the shift changed the frames
    _check_consistent(blurred, load_controller())
    assert blurred.meta["motion_blur"] == 1.0 and zero.meta["motion_blur"] == 0.0 and "|v|" in blurred.meta["perception_map"]


def test_per_frame_shift_is_the_scalar_map_frame_by_frame():
    from sdcp.mountain_car.perception import blur_input

    p = np.array([-0.9, -0.5, -0.2, 0.3])
    d = np.array([0.0, 0.005, 0.04, 0.075])
    batched = blur_input(p, d, 40, 60)
    for i in range(p.size):
        np.testing.assert_array_equal(batched[i], blur_input(p[i : i + 1], float(d[i]), 40, 60)[0])
    with pytest.raises(InputError, match="one per position"):
        blur_input(p, d[:3], 40, 60)
    with pytest.raises(InputError, match=">= 0"):
        blur_input(p, -d, 40, 60)


@pytest.mark.skipif(not default_perception_path().exists(), reason="no shipped perception CNN in models/")
def test_motion_blur_error_grows_with_speed():
    """At the shipped resolution and the chosen K (BENCHMARKS.md, Motion blur), the shipped CNN's
    error over the track grows with the speed of the frame: the frames moved further."""
    from sdcp.mountain_car.perception import blur_input, load_perception

    cnn = load_perception()
    h, w = cnn.arch.height, cnn.arch.width
    p = np.linspace(-1.15, 0.45, 160)
    mean_error = [np.abs(cnn.predict(blur_input(p, 0.005 + 1.0 * speed, h, w)) - p).mean() for speed in (0.0, 0.035, 0.07)]
    assert mean_error[0] < mean_error[1] < mean_error[2], mean_error
    assert mean_error[2] > 2 * mean_error[0], mean_error


def test_cli_refuses_negative_motion_blur(capsys):
    from sdcp.cli import main

    assert main(["collect", "--n", "2", "--motion-blur", "-1", "--out", "/tmp/never.npz"]) == 2
    assert "sdcp: error" in capsys.readouterr().err
