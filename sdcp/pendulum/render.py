"""Frames of gymnasium's pendulum scene, batched: `render(theta, size=500) -> uint8 gray (N, size, size)`.

How: gymnasium 1.4 `Pendulum-v1.render` with the primitives of sdcp.render_primitives, pixel for pixel:
  white surface, scale = size / 4.4, offset = size // 2; rod = rectangle (0, -0.1 scale) .. (scale,
  0.1 scale) rotated by theta + pi/2 (pygame Vector2.rotate_rad: angle reduced to [0, 2 pi), exact at
  multiples of pi/2) and shifted by offset, vertices truncated by gfxdraw's int(); aapolygon +
  filled_polygon in (204, 77, 77); aacircle + filled_circle of radius int(0.1 scale) in the same colour
  at the axle and at the rod's end (end point truncated to int); axle int(0.05 scale) in black; the
  surface flipped vertically. Channels G and B get the same operations with the same colour (77),
  so R and G are drawn and B = G; gray = PIL's L of the RGB frame.
Not drawn: the torque arrow (gymnasium blits it only when a last action exists; none after reset),
  so frames equal gymnasium's for a state set without a last action.
Smaller sizes draw the same scene at that scale (a direct rendering, not a shrunk big frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import InputError
from ..render_primitives import aacircle_groups, draw_aacircle, draw_aapolygon, filled_circle_offsets, to_gray

BASE_SIZE = 500
ROD_RGB = (204, 77, 77)
_EPSILON = 1e-6  # pygame's VECTOR_EPSILON: rotate_rad is exact within it of a multiple of pi/2


@dataclass(frozen=True)
class Scene:
    size: int
    scale: float
    offset: int
    bob: tuple  # (ring, disc) of radius int(0.1 scale)
    axle: tuple  # (ring, disc) of radius int(0.05 scale)

    @staticmethod
    @lru_cache(maxsize=8)
    def at(size: int) -> "Scene":
        if size < 16:
            raise InputError(f"pendulum frames must be at least 16 x 16, got {size}")
        scale = size / 4.4
        r, ra = int(0.2 * scale / 2), int(0.05 * scale)
        return Scene(size, scale, size // 2, (aacircle_groups(r), filled_circle_offsets(r)), (aacircle_groups(ra), filled_circle_offsets(ra)))


def _rotate(x: float, y: float, angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """pygame 2.6 math.c `_vector2_rotate_helper` for one vector and many angles."""
    a = np.fmod(angle, 2 * math.pi)
    a = np.where(a < 0, a + 2 * math.pi, a)
    c, s = np.cos(a), np.sin(a)
    rx, ry = c * x - s * y, s * x + c * y
    exact = np.fmod(a + _EPSILON, math.pi / 2) < 2 * _EPSILON
    quarter = ((a + _EPSILON) // (math.pi / 2)).astype(np.int64) % 4
    ex = np.choose(quarter, [x, -y, -x, y])
    ey = np.choose(quarter, [y, x, -y, -x])
    return np.where(exact, ex, rx), np.where(exact, ey, ry)


def render(theta, size: int = BASE_SIZE, chunk: int = 1024) -> np.ndarray:
    """Gray frames of the pendulum at every angle (theta = 0 upright): uint8 (N, size, size), row 0 on top.

    A frame depends on the angle only through the truncated vertices and rod end, so each distinct
    integer geometry is drawn once (at small sizes a few hundred cover every angle)."""
    th = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    if th.ndim != 1:
        raise InputError(f"render: angles must be a 1-d array, got shape {th.shape}")
    if not np.isfinite(th).all():
        raise InputError("render: angles must be finite")
    scene = Scene.at(int(size))
    geometry, which = np.unique(_geometry(scene, th), axis=0, return_inverse=True)
    drawn = np.empty((geometry.shape[0], scene.size, scene.size), dtype=np.uint8)
    for start in range(0, geometry.shape[0], chunk):
        part = geometry[start : start + chunk]
        drawn[start : start + part.shape[0]] = _draw(scene, part)
    return drawn[which.reshape(-1)]


def _geometry(scene: Scene, th: np.ndarray) -> np.ndarray:
    """int64 (N, 10): rod vertices x (4), y (4) and rod end (x, y), surface coordinates, as gymnasium's int()."""
    s, off = scene.scale, scene.offset
    angle = th + np.pi / 2
    corners = ((0.0, -0.1 * s), (0.0, 0.1 * s), (s, 0.1 * s), (s, -0.1 * s))  # (l, b), (l, t), (r, t), (r, b)
    rot = [_rotate(cx, cy, angle) for cx, cy in corners]
    xs = [x for x, _ in rot] + [y for _, y in rot] + list(_rotate(s, 0.0, angle))
    return np.trunc(np.stack(xs, axis=1) + off).astype(np.int64)


def _draw(scene: Scene, geometry: np.ndarray) -> np.ndarray:
    vx, vy, ex, ey = geometry[:, 0:4], geometry[:, 4:8], geometry[:, 8], geometry[:, 9]
    centre = np.full(geometry.shape[0], scene.offset, dtype=np.int64)
    channels = []
    for colour in ROD_RGB[:2]:
        img = np.full((geometry.shape[0], scene.size, scene.size), 255, dtype=np.uint8)
        draw_aapolygon(img, vx, vy, colour)
        draw_aacircle(img, centre, centre, *scene.bob, colour)
        draw_aacircle(img, ex, ey, *scene.bob, colour)
        draw_aacircle(img, centre, centre, *scene.axle, 0)
        channels.append(img[:, ::-1, :])  # pygame.transform.flip(surf, False, True)
    r, g = channels
    return to_gray(np.stack([r, g, g], axis=-1))
