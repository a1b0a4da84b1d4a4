"""Train the pendulum's stabilising controller by imitation, and check its property.

Expert: u = 2 tanh(-(KP theta + KD theta_dot)) (a saturated PD law; the gains hold every start of the
  initial set |theta| <= 0.2, |theta_dot| <= 0.3 with true states and with angle errors of +-0.05,
  constant or random, that the blurred CNN makes at |theta_dot| <= 1.5, see BENCHMARKS.md).
Network (Verisig DNN YAML; the engine's problem format): 2 -> 16 tanh -> 16 tanh -> 1 tanh -> 1 linear
  (x 2, fixed), raw inputs (theta_hat, theta_dot): the input scaling is folded into layer 1, and the
  last layer maps tanh's [-1, 1] to the torque range, so |u| <= 2 and gymnasium's torque clip is the
  identity. Fitted by MSE (full-batch Adam, cosine schedule, seeded) on states over the operating box
  plus the expert's own closed-loop states with angle jitter (perception errors move theta_hat).
Property (`check_property`): from every start of a grid over the initial set, closed loop with the
  CNN in the loop (clean or blurred), for `steps` steps: max |theta| <= THETA_MAX, |theta_dot| stays
  below the speed clip, and the pendulum settles: |theta| <= SETTLE over the last `settle_steps` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..world.controller import Controller
from ..world.training import fit_imitation
from .collect import INITIAL, closed_loop
from .dynamics import MAX_SPEED, MAX_TORQUE, step

KP, KD = 8.0, 1.5
THETA_MAX = 0.3  # rad
SETTLE = 0.1  # rad
# The training box: inputs the controller meets (starts, overshoot, perception errors), scaled to [-1, 1].
TRAIN_BOX = (0.6, 3.0)


def expert(theta_hat, theta_dot) -> np.ndarray:
    return MAX_TORQUE * np.tanh(-(KP * np.asarray(theta_hat) + KD * np.asarray(theta_dot)))


@dataclass(frozen=True)
class PropertyCheck:
    starts: int
    max_theta: float  # max over starts and steps of |theta|
    max_theta_dot: float
    max_final_theta: float  # max |theta| over the last settle_steps steps
    max_error: float  # max perception error seen

    def holds(self) -> bool:
        return self.max_theta <= THETA_MAX and self.max_theta_dot < MAX_SPEED and self.max_final_theta <= SETTLE


def check_property(controller, cnn, exposure: float, samples: int = 5, grid: tuple[int, int] = (41, 31), steps: int = 100,
                   settle_steps: int = 20, initial=INITIAL) -> PropertyCheck:
    """Closed loop from a grid x grid of starts in `initial`, with the CNN in the loop; see the module docstring."""
    th0, thd0 = np.meshgrid(np.linspace(*initial[0], grid[0]), np.linspace(*initial[1], grid[1]))
    states, est, _ = closed_loop(th0.ravel(), thd0.ravel(), steps, controller, cnn, exposure, samples)
    th = np.abs(states[:, :, 0])
    return PropertyCheck(int(th.shape[0]), float(th.max()), float(np.abs(states[:, :, 1]).max()), float(th[:, -settle_steps:].max()),
                         float(np.abs(est - states[:, :, 0]).max()))


def _training_states(rng: np.random.Generator, n_uniform: int, n_jitter: int) -> np.ndarray:
    a, b = TRAIN_BOX
    uniform = np.column_stack([rng.uniform(-a, a, n_uniform), rng.uniform(-b, b, n_uniform)])
    th, thd = rng.uniform(*INITIAL[0], 400), rng.uniform(*INITIAL[1], 400)
    visited = []
    for _ in range(100):
        visited.append(np.column_stack([th, thd]))
        th, thd = step(th, thd, expert(th + rng.uniform(-0.05, 0.05, th.shape), thd))
    visited = np.concatenate(visited)
    pick = visited[rng.integers(0, len(visited), n_jitter)]
    return np.concatenate([uniform, visited, pick + np.column_stack([rng.normal(0, 0.05, n_jitter), np.zeros(n_jitter)])])


def train_controller(seed: int = 0, epochs: int = 1500, progress: bool = True) -> Controller:
    """Fit the network to the expert (seeded); the property is checked by the caller (it needs a CNN)."""
    import torch

    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    x = _training_states(rng, 10000, 10000)
    y = expert(x[:, 0], x[:, 1])
    scale = np.array(TRAIN_BOX)
    xt, yt = torch.tensor(x / scale), torch.tensor(y)
    net = torch.nn.Sequential(
        torch.nn.Linear(2, 16), torch.nn.Tanh(), torch.nn.Linear(16, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1), torch.nn.Tanh(),
        torch.nn.Linear(1, 1),
    ).double()
    out = net[-1]
    with torch.no_grad():  # the torque range: u = 2 tanh(...), not trained
        out.weight.fill_(MAX_TORQUE)
        out.bias.zero_()
    out.requires_grad_(False)
    fit_imitation(net, xt, yt, epochs, "train pendulum controller", progress)
    with torch.no_grad():
        net[0].weight.div_(torch.tensor(scale))
    return Controller.from_torch_module(net)
