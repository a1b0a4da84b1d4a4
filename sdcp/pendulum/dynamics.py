"""The pendulum plant: gymnasium `Pendulum-v1`'s step, vectorised.

What: `step(theta, theta_dot, u) -> (theta, theta_dot)`; constants G, M, L, DT, MAX_TORQUE, MAX_SPEED;
  `PLANT` = the same update as problem-format expressions (for the engine and the System).
Semantics (gymnasium 1.4 envs/classic_control/pendulum.py, in this order): u = clip(u, -2, 2);
  thdot' = thdot + (3 g / (2 l) sin(th) + 3 / (m l^2) u) dt; thdot' = clip(thdot', -8, 8);
  th' = th + thdot' dt (the NEW thdot). theta = 0 is upright; theta is not wrapped (only gym's cost is).
Recoverability: holding still needs |3 u| >= 15 |sin theta|, so with |u| <= 2 only |theta| < asin(0.4)
  ~ 0.41 rad can be held at rest.
"""

from __future__ import annotations

import numpy as np

G, M, L, DT = 10.0, 1.0, 1.0, 0.05
MAX_TORQUE, MAX_SPEED = 2.0, 8.0
VARIABLES = ("theta", "theta_dot")
# The state domains the data format records: one turn either way, and the speed clip.
DOMAINS = {"theta": (-np.pi, np.pi), "theta_dot": (-MAX_SPEED, MAX_SPEED)}

# The update as problem-format assignments (3 g / (2 l) = 15, 3 / (m l^2) = 3). The two clips are
# left out: a tanh controller scaled by 2 never leaves [-2, 2], and the property keeps |thdot| < 8
# (tests check both on the closed loop), so the clips are the identity on every verified trajectory.
PLANT = (
    ("theta_dot", "theta_dot + (15*sin(theta) + 3*u)*0.05"),
    ("theta", "theta + theta_dot*0.05"),
)


def step(theta, theta_dot, u):
    """One gymnasium Pendulum-v1 step for arrays that broadcast (float64)."""
    u = np.clip(np.asarray(u, dtype=np.float64), -MAX_TORQUE, MAX_TORQUE)
    th = np.asarray(theta, dtype=np.float64)
    thdot = np.asarray(theta_dot, dtype=np.float64) + (3 * G / (2 * L) * np.sin(th) + 3.0 / (M * L**2) * u) * DT
    thdot = np.clip(thdot, -MAX_SPEED, MAX_SPEED)
    return th + thdot * DT, thdot
