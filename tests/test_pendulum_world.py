"""The pendulum world: dynamics and renderer against gymnasium, the plant as problem-format expressions
through the engine, and the motion-blur map."""

import os

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.pendulum.dynamics import PLANT, step
from sdcp.pendulum.perception import angle_error, motion_blur_input
from sdcp.pendulum.render import render
from sdcp.render_primitives import to_gray


@pytest.fixture(scope="module")
def gym_env():
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    gym = pytest.importorskip("gymnasium")
    pytest.importorskip("pygame")
    env = gym.make("Pendulum-v1", render_mode="rgb_array").unwrapped
    env.reset(seed=0)
    return env


def test_step_matches_gymnasium(gym_env):
    rng = np.random.default_rng(0)
    # ordinary states, both clips (torque beyond +-2, speed beyond +-8) and unwrapped angles
    cases = [(rng.uniform(-4, 4), rng.uniform(-8, 8), rng.uniform(-3, 3)) for _ in range(200)] + [(0.5, 7.9, 2.5), (-0.5, -7.95, -5.0), (7.0, 0.0, 0.0)]
    for th, thdot, u in cases:
        gym_env.state = np.array([th, thdot])
        gym_env.step(np.array([u]))
        ours = step(th, thdot, u)
        assert np.array_equal(np.array(ours), gym_env.state), (th, thdot, u)


def test_render_matches_gymnasium_pixel_for_pixel(gym_env):
    rng = np.random.default_rng(1)
    # the exact quarter turns (pygame rotates them exactly), unwrapped angles and random ones
    ths = np.concatenate([[0.0, np.pi / 2, -np.pi / 2, np.pi, 2 * np.pi, -7.0], rng.uniform(-np.pi, np.pi, 24)])
    theirs = []
    for th in ths:
        gym_env.state, gym_env.last_u = np.array([th, 0.0]), None  # no last action: no torque arrow
        theirs.append(to_gray(gym_env.render()))
    diff = np.abs(render(ths).astype(int) - np.stack(theirs).astype(int))
    assert (diff > 8).mean() < 1e-3  # Mountain Car's target
    assert (diff > 0).mean() < 1e-5  # in fact bit-exact


def test_small_frames_are_direct_renderings():
    f = render(np.array([0.0, 0.5, np.pi]), 64)
    assert f.shape == (3, 64, 64) and f.dtype == np.uint8 and f[0, 0, 0] == 255
    up, down = np.nonzero(f[0] < 255)[0], np.nonzero(f[2] < 255)[0]
    assert up.min() < 20 and up.max() <= 34  # upright: the rod above the axle (row 32)
    assert down.min() >= 30 and down.max() > 44
    assert (f[0] != f[1]).any()


def test_plant_expressions_through_the_engine():
    """PLANT (no clips) with a linear controller and a constant measurement bound: every sampled
    trajectory of the abstract loop, extreme and random noise, stays in the engine's sets."""
    from sdcp.verify.reach import reach

    eta, steps = 0.02, 30
    layers = [{"weights": [[-4.0, -1.0]], "biases": [0.0], "activation": "tanh"}, {"weights": [[2.0]], "biases": [0.0], "activation": "linear"}]
    problem = {
        "format": "sdcp-problem/1", "variables": ["theta", "theta_dot"], "locals": ["y", "u"],
        "initial": {"mode": "run", "box": {"theta": [0.1, 0.102], "theta_dot": [-0.01, 0.01]}}, "steps": steps,
        "modes": {"run": {"update": [{"measure": "y", "expr": "theta", "bound": {"kind": "constant", "eta": eta}},
                                     {"assign": "u", "expr": "h(y, theta_dot)"}]
                          + [{"assign": v, "expr": e} for v, e in PLANT]}},
        "networks": {"h": {"layers": layers}},
    }
    res = reach(problem, threads=1)
    assert res.status == "ok"
    rng = np.random.default_rng(0)
    n = 400
    th, thd = rng.uniform(0.1, 0.102, n), rng.uniform(-0.01, 0.01, n)
    sign = rng.choice([-1.0, 1.0], n)
    for k in range(steps + 1):
        for i, x in enumerate((th, thd)):
            assert (x >= res.hull[k, i, 0]).all() and (x <= res.hull[k, i, 1]).all(), k
        w = np.where(np.arange(n) < n // 2, sign * eta, rng.uniform(-eta, eta, n))  # constant extremes, random
        u = 2 * np.tanh(-4 * (th + w) - thd)
        assert np.abs(u).max() <= 2  # the torque clip is the identity
        th, thd = step(th, thd, u)
    # not vacuous: adversarial samples (same sign every step) spread 0.10 rad by step 30, the engine 0.80
    assert res.width("theta").max() < 1.0


def test_motion_blur():
    th = np.array([0.1, 0.1, 0.1])
    clean = motion_blur_input(th, 0.0, 0.0)
    assert np.array_equal(clean, motion_blur_input(th, np.array([0.0, 1.0, -1.0]), 0.0))  # exposure 0: clean
    blurred = motion_blur_input(th, np.array([0.0, 2.0, -2.0]), 0.05)
    assert np.allclose(blurred[0], clean[0], atol=1e-6)  # no rotation, no smear
    assert (blurred[1] != clean[1]).any() and (blurred[1] != blurred[2]).any()
    # the smear covers more pixels than the clean frame, and about the same ink (an average of frames)
    assert (blurred[1] > 0).sum() > (clean[1] > 0).sum()
    assert abs(blurred[1].sum() - clean[1].sum()) / clean[1].sum() < 0.1
    with pytest.raises(InputError, match="exposure"):
        motion_blur_input(th, 1.0, -0.1)


def test_angle_error_is_on_the_circle():
    assert np.allclose(angle_error(np.array([np.pi - 0.01, 0.3]), np.array([-np.pi + 0.01, 0.1])), [0.02, 0.2])


def test_bad_input():
    with pytest.raises(InputError, match="finite"):
        render(np.array([np.nan]))
    with pytest.raises(InputError, match="at least"):
        render(np.array([0.0]), 8)
