"""Train the project's own controller by imitation of an energy-pumping expert.

What: `search_expert` finds a policy u = a tanh(k (v + c) + kp (p - p_ref)) (push with the velocity,
a little late, with a position term) on a grid: among the policies that keep the safety property
(reach the goal from every start in the initial set, reward >= 90, within `max_steps` steps, so that
the case study's 90-step horizon covers the climb; also with uniform position errors of +-0.03), it
takes the most position-sensitive one (mean |u(p + 0.02, v) - u(p - 0.02, v)| / 2 over its own
closed-loop states). A velocity-only policy would make perception errors, and so the case study's
perception bounds, irrelevant to the reach sets. `train_controller` then fits a
2 -> 16 sigmoid -> 16 sigmoid -> 1 tanh network to the expert by MSE on states from the whole state
space plus the expert's own closed-loop states (with position and velocity jitter), and checks the
property on a fine grid of starts.
Output: a `Controller` (raw inputs: input scaling is folded into the first layer, as Verisig expects).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..world.controller import Controller
from ..world.training import fit_imitation
from .dynamics import MAX_POS, MAX_SPEED, MIN_POS, simulate

INITIAL_SET = (-0.59, -0.40)  # the Verisig property's initial positions (v0 = 0)


@dataclass(frozen=True)
class Expert:
    gain: float  # k
    shift: float  # c
    amplitude: float  # a
    position_gain: float = 0.0  # kp
    position_ref: float = -0.5  # p_ref

    def __call__(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        z = self.gain * (np.asarray(v) + self.shift) + self.position_gain * (np.asarray(p) - self.position_ref)
        return self.amplitude * np.tanh(z)


@dataclass(frozen=True)
class PropertyCheck:
    reached_all: bool
    min_reward: float
    max_reward: float
    min_steps: int
    max_steps: int

    def holds(self, reward: float = 90.0) -> bool:
        return self.reached_all and self.min_reward >= reward


def check_property(policy, n_starts: int = 1901, horizon: int = 400, initial=INITIAL_SET) -> PropertyCheck:
    """Roll `policy` out from `n_starts` equally spaced p0 in `initial`, v0 = 0, with true states."""
    r = simulate(np.linspace(*initial, n_starts), policy, horizon)
    return PropertyCheck(bool(r.reached.all()), float(r.rewards.min()), float(r.rewards.max()), int(r.lengths.min()), int(r.lengths.max()))


def position_sensitivity(policy, rollout, delta: float = 0.02) -> float:
    """Mean |u(p + delta, v) - u(p - delta, v)| / 2 over the visited states of `rollout`."""
    s = rollout.states[~np.isnan(rollout.states[:, :, 0])]
    return float(np.mean(np.abs(policy(s[:, 0] + delta, s[:, 1]) - policy(s[:, 0] - delta, s[:, 1]))) / 2)


def _holds(r, max_steps: int) -> bool:
    return bool(r.reached.all() and r.lengths.max() <= max_steps and r.rewards.min() >= 90.0)


def search_expert(max_steps: int = 90, n_starts: int = 77, noise: float = 0.03, control_error: float = 0.05, seed: int = 0) -> Expert:
    """Grid search over (k, c, a, kp, p_ref): the most position-sensitive expert that keeps the property.

    The property must hold with true states, with seeded uniform position errors of +-`noise`
    (perception errors must not break the climb) and with a constant control offset of
    +-`control_error` (the network only approximates the expert: near-critical experts whose climb
    flips with a small control error are rejected); gains are capped at 100 to keep the network's
    slope moderate.
    """
    starts = np.linspace(*INITIAL_SET, n_starts)
    best, best_score = None, -np.inf
    for k in (40.0, 60.0, 80.0, 100.0):
        for c in np.linspace(-0.01, 0.01, 9):
            for a in (0.7, 0.85, 1.0):
                for kp in (-5.0, -2.0, -1.0, 0.0, 1.0, 2.0, 5.0):
                    for p_ref in (-0.9, -0.6, -0.5) if kp else (-0.5,):
                        e = Expert(k, round(float(c), 6), a, kp, p_ref)
                        r = simulate(starts, e, 300)
                        if not _holds(r, max_steps):
                            continue
                        rng = np.random.default_rng(seed)
                        perturbed = [lambda p, v: e(p + rng.uniform(-noise, noise, np.shape(p)), v)]
                        perturbed += [lambda p, v, d=d: np.clip(e(p, v) + d, -1.0, 1.0) for d in (-control_error, control_error)]
                        if not all(_holds(simulate(starts, f, 300), max_steps) for f in perturbed):
                            continue
                        score = position_sensitivity(e, r)
                        if score > best_score:
                            best, best_score = e, score
    if best is None:
        raise InputError(f"no expert policy reaches the goal within {max_steps} steps")
    return best


def _training_states(expert: Expert, rng: np.random.Generator, n_uniform: int, n_jitter: int) -> np.ndarray:
    uniform = np.column_stack([rng.uniform(MIN_POS, MAX_POS, n_uniform), rng.uniform(-MAX_SPEED, MAX_SPEED, n_uniform)])
    r = simulate(rng.uniform(-0.65, -0.35, 400), expert, 300)
    visited = r.states[~np.isnan(r.states[:, :, 0])]
    pick = visited[rng.integers(0, len(visited), n_jitter)]
    # jitter: perception errors move p_hat, so the network must follow the expert around its path
    jitter = pick + np.column_stack([rng.normal(0, 0.1, n_jitter), rng.normal(0, 0.005, n_jitter)])
    jitter[:, 0] = np.clip(jitter[:, 0], MIN_POS, MAX_POS)
    jitter[:, 1] = np.clip(jitter[:, 1], -MAX_SPEED, MAX_SPEED)
    return np.concatenate([uniform, visited, jitter])


def train_controller(seed: int = 0, epochs: int = 3000, expert: Expert | None = None, progress: bool = True) -> tuple[Controller, Expert, PropertyCheck]:
    """Fit the network to the expert (full-batch Adam, seeded); return it, the expert and its property check."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    expert = expert or search_expert()
    x = _training_states(expert, rng, 20000, 20000)
    y = expert(x[:, 0], x[:, 1])
    # train on inputs scaled to about [-1, 1]; the scaling is folded into layer 1 afterwards
    scale = np.array([MAX_POS - MIN_POS, 2 * MAX_SPEED]) / 2
    centre = np.array([(MAX_POS + MIN_POS) / 2, 0.0])
    xt = torch.tensor((x - centre) / scale)
    yt = torch.tensor(y)
    net = torch.nn.Sequential(
        torch.nn.Linear(2, 16), torch.nn.Sigmoid(), torch.nn.Linear(16, 16), torch.nn.Sigmoid(), torch.nn.Linear(16, 1), torch.nn.Tanh()
    ).double()
    fit_imitation(net, xt, yt, epochs, "train controller", progress)
    with torch.no_grad():
        first = net[0]
        b = first.bias - (first.weight / torch.tensor(scale)) @ torch.tensor(centre)
        first.weight.div_(torch.tensor(scale))
        first.bias.copy_(b)
    ctrl = Controller.from_torch_module(net)
    return ctrl, expert, check_property(ctrl)
