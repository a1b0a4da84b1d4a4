"""Renderer fidelity (against gymnasium's own renderer and the authors' canonical CNN) and scaling."""

import os
from pathlib import Path

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.mountain_car.render import render, to_gray

REFERENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "perception" / "canonical_state_estimator.npz"


@pytest.fixture(scope="module")
def gym_env():
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("pygame")
    env = gym.make("MountainCarContinuous-v0", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    return env


def _gym_frames(env, ps):
    out = []
    for p in ps:
        env.state = np.array([p, 0.0])
        out.append(to_gray(env.render()))
    return np.stack(out)


def test_matches_gymnasium_pixel_for_pixel(gym_env):
    # positions the car takes between the walls, the flat spot near theta = 0 (p = -pi/6) and the goal
    rng = np.random.default_rng(0)
    ps = np.concatenate([rng.uniform(-1.1, 0.5, 24), -np.pi / 6 + rng.uniform(-0.01, 0.01, 4), [0.45, 0.449]])
    ours, theirs = render(ps), _gym_frames(gym_env, ps)
    diff = np.abs(ours.astype(int) - theirs.astype(int))
    assert (diff > 8).mean() < 1e-3  # the target
    assert (diff > 0).mean() < 1e-5  # in fact bit-exact away from the surface borders


def test_gray_levels():
    f = render(np.array([-0.5]))[0]
    assert f[0, 0] == 255 and f.dtype == np.uint8 and f.shape == (400, 600)
    assert (f == 0).any() and (f == 128).any() and (f == 181).any()  # car, wheels, flag


@pytest.mark.skipif(not REFERENCE.exists(), reason="../shared/reference absent (authors' CNN)")
def test_canonical_cnn_oracle():
    pytest.importorskip("torch")
    from sdcp.mountain_car.perception import load_perception, to_input

    cnn = load_perception(REFERENCE)
    ps = np.linspace(-1.1, 0.5, 17)
    err = np.abs(cnn.predict(to_input(render(ps))) - ps)  # one torch thread: tests/conftest.py
    assert err.mean() <= 0.003  # 0.0018 on gymnasium's own frames (PROVENANCE.md)


def test_small_resolution_is_a_direct_rendering():
    f = render(np.array([-0.5, 0.0]), 60, 90)
    assert f.shape == (2, 60, 90)
    assert (f[0] != f[1]).any()
    # the two frames differ only around the two cars' scaled positions (x = 35 and 60 at width 90)
    cols = np.nonzero((f[0] != f[1]).any(axis=0))[0]
    assert set(cols) <= set(range(35 - 6, 35 + 6)) | set(range(60 - 6, 60 + 6))
    assert any(c > 50 for c in cols) and any(c < 40 for c in cols)


def test_bad_input():
    with pytest.raises(InputError, match="finite"):
        render(np.array([np.nan]))
    with pytest.raises(InputError, match="at least"):
        render(np.array([0.0]), 4, 6)
