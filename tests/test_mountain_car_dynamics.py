"""Plant step: simulator order vs gymnasium, the paper's form, the wall, the goal freeze, numpy == torch."""

import numpy as np
import pytest

from sdcp.errors import InputError
from sdcp.mountain_car import GOAL, MAX_SPEED, MIN_POS, simulate, step


def test_simulator_order_by_hand():
    p, v, u = -0.5, 0.01, 0.7
    v1 = v + 0.0015 * u - 0.0025 * np.cos(3 * p)
    pn, vn = step(np.array([p]), np.array([v]), np.array([u]))
    assert vn[0] == v1 and pn[0] == p + v1  # position moves by the NEW velocity


def test_paper_order_uses_old_velocity_and_no_clip():
    pn, vn = step(np.array([-0.5]), np.array([0.2]), np.array([3.0]), semantics="paper")
    assert pn[0] == -0.5 + 0.2
    assert vn[0] == 0.2 + 0.0015 * 3.0 - 0.0025 * np.cos(-1.5)


def test_clips_and_left_wall():
    pn, vn = step(np.array([-1.19, 0.0]), np.array([-0.07, 0.1]), np.array([-5.0, 1.0]))
    assert pn[0] == MIN_POS and vn[0] == 0.0  # wall: stopped
    assert vn[1] == MAX_SPEED


def test_goal_freezes_the_car():
    pn, vn = step(np.array([GOAL, 0.5]), np.array([0.03, 0.01]), np.array([1.0, -1.0]))
    assert list(pn) == [GOAL, 0.5] and list(vn) == [0.03, 0.01]


def test_numpy_equals_torch():
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(0)
    p, v, u = rng.uniform(-1.2, 0.6, 500), rng.uniform(-0.07, 0.07, 500), rng.uniform(-1.5, 1.5, 500)
    for sem in ("simulator", "paper"):
        pn, vn = step(p, v, u, sem)
        pt, vt = step(torch.tensor(p), torch.tensor(v), torch.tensor(u), sem)
        np.testing.assert_allclose(pt.numpy(), pn, atol=1e-15)
        np.testing.assert_allclose(vt.numpy(), vn, atol=1e-15)


def test_torch_is_differentiable():
    torch = pytest.importorskip("torch")
    u = torch.tensor([0.3], dtype=torch.float64, requires_grad=True)
    p, v = step(torch.tensor([-0.5], dtype=torch.float64), torch.tensor([0.0], dtype=torch.float64), u)
    p.sum().backward()
    assert abs(u.grad.item() - 0.0015) < 1e-15


def test_matches_gymnasium():
    gym = pytest.importorskip("gymnasium")
    env = gym.make("MountainCarContinuous-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(200):
        s = np.array([rng.uniform(-1.2, 0.44), rng.uniform(-0.07, 0.07)])
        u = rng.uniform(-1.2, 1.2)
        env.state = s.copy()
        env.step(np.array([u]))
        pn, vn = step(s[:1], s[1:], np.array([u]))
        assert abs(env.state[0] - pn[0]) < 1e-6 and abs(env.state[1] - vn[0]) < 1e-7  # gym keeps float32


def test_bad_input():
    with pytest.raises(InputError, match="semantics"):
        step(np.zeros(1), np.zeros(1), np.zeros(1), semantics="euler")
    with pytest.raises(InputError, match="non-finite"):
        simulate(np.array([np.nan]), lambda p, v: 0 * p, 5)
