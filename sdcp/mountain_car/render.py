"""The canonical perception map s(p): gray frames of the gymnasium Mountain Car scene, batched.

What: `render(positions, height=400, width=600) -> uint8 (N, H, W)`; 255 = white background.
How: a numpy re-implementation of the primitives gymnasium's renderer calls, pixel for pixel:
  track  pygame.draw.aalines (pygame 2.6 draw.c `draw_aaline`: Wu-style, C float32 arithmetic,
         blended with the pixel below) - static, drawn once per resolution in float32 scalars;
  car    pygame.gfxdraw.aapolygon + filled_polygon (SDL_gfx `_aalineColor` with 8-bit error
         accumulator and `filledPolygonColorMT` with 16.16 fixed-point scanlines), vertices
         truncated to int as gymnasium does; vectorised over cars;
  wheels gfxdraw.aacircle + filled_circle (SDL_gfx `aaellipseColor`, `filledCircleColor`), grey 128;
  flag   gfxdraw.vline + aapolygon + filled_polygon in (204, 204, 0), drawn last; since every flag
         operation is a per-pixel function of the gray below, it is applied as a lookup table.
  SDL_gfx blending (`_putPixelAlpha`, 32 bpp): new = old + ((colour - old) * alpha >> 8), alpha =
  255 * weight >> 8; every colour but the flag is gray, so frames stay gray until the flag, whose
  RGB result is converted with PIL's "L" rule (299 R + 587 G + 114 B, rounded) - the flag is 181.
Scaling: other resolutions draw the same scene with the geometry scaled (x by W/600, y by H/400:
  track points, car box 40 x 20, clearance 10, wheel radius int(8 k), flag 50/25/10 px) through the
  same primitives, so a small frame is a direct rendering, not a shrunk big one.
Known deviation: SDL_gfx clips a car edge against the surface geometrically (`_clipLine`); here
  pixels outside the surface are just dropped, which differs only while the car overlaps the left
  border (p < -1.14) or the right one.
Source: gymnasium continuous_mountain_car.py `render`; pygame 2.6.1 src_c/draw.c,
  src_c/SDL_gfx/SDL_gfxPrimitives.c, src_c/math.c (Vector2.rotate_rad).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import InputError
from ..render_primitives import aacircle_groups, blend, draw_aacircle, draw_aapolygon, filled_circle_offsets, gfx_aaline, gfx_filled_polygon_mask, to_gray
from .dynamics import GOAL, MAX_POS, MIN_POS

BASE_HEIGHT, BASE_WIDTH = 400, 600
WHEEL_GRAY = 128
FLAG_RGB = (204, 204, 0)
_F = np.float32


def _height(x):
    return np.sin(3 * x) * 0.45 + 0.55


def _pygame_aalines(img: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> None:
    """pygame 2.6 `draw.aalines(closed=False)` in black with blending, C float32 arithmetic (scalar)."""
    h, w = img.shape
    for j in range(1, len(xs)):
        _pygame_aaline(img, _F(xs[j - 1]), _F(ys[j - 1]), _F(xs[j]), _F(ys[j]), h, w)


def _pygame_aaline(img, from_x, from_y, to_x, to_y, h, w) -> None:
    one = _F(1.0)

    def plot(x, y, brightness):
        if 0 <= x < w and 0 <= y < h:
            # (Uint8)(brightness * 0 + (1 - brightness) * background), in float32
            img[y, x] = int(_F(_F(brightness * _F(0.0)) + _F(_F(one - brightness) * _F(img[y, x]))))

    dx, dy = _F(to_x - from_x), _F(to_y - from_y)
    if abs(dx) < 0.0001 and abs(dy) < 0.0001:
        plot(int(math.floor(from_x + 0.5)), int(math.floor(from_y + 0.5)), one)
        return
    clip_left, clip_top = _F(-1.0), _F(-1.0)
    clip_right, clip_bottom = _F(clip_left + _F(w) + one), _F(clip_top + _F(h) + one)
    steep = abs(dx) < abs(dy)
    if steep:
        from_x, from_y, to_x, to_y, dx, dy = from_y, from_x, to_y, to_x, dy, dx
        clip_left, clip_top, clip_right, clip_bottom = clip_top, clip_left, clip_bottom, clip_right
    if dx < 0:
        from_x, to_x, from_y, to_y = to_x, from_x, to_y, from_y
        dx, dy = _F(-dx), _F(-dy)
    if to_x <= clip_left or from_x >= clip_right:
        return
    gradient = _F(dy / dx)
    if from_x < clip_left:
        from_y = _F(from_y + _F(gradient * _F(clip_left - from_x)))
        from_x = clip_left
    if to_x > clip_right:
        to_y = _F(to_y + _F(gradient * _F(clip_right - to_x)))
        to_x = clip_right
    if gradient > 0:
        if to_y <= clip_top or from_y >= clip_bottom:
            return
        if from_y < clip_top:
            from_x = _F(from_x + _F(_F(clip_top - from_y) / gradient))
            from_y = clip_top
        if to_y > clip_bottom:
            to_x = _F(to_x + _F(_F(clip_bottom - to_y) / gradient))
            to_y = clip_bottom
    else:
        if from_y <= clip_top or to_y >= clip_bottom:
            return
        if to_y < clip_top:
            to_x = _F(to_x + _F(_F(clip_top - to_y) / gradient))
            to_y = clip_top
        if from_y > clip_bottom:
            from_x = _F(from_x + _F(_F(clip_bottom - from_y) / gradient))
            from_y = clip_bottom
    from_y, to_y = _F(from_y + one), _F(to_y + one)  # one pixel down so (int) rounds down

    def put(x, y, brightness):  # (x, y) in the possibly swapped frame
        if steep:
            plot(y, x, brightness)
        else:
            plot(x, y, brightness)

    x_start = int(from_x)
    y_end = intersect_y = _F(from_y + _F(gradient * _F(_F(x_start) - from_x)))
    if to_x > _F(clip_left + one):
        x_gap = _F(_F(1 + x_start) - from_x)
        brightness = _F(y_end - _F(int(y_end)))
        if int(y_end) < y_end:
            put(x_start, int(y_end), _F(brightness * x_gap))
        put(x_start, int(y_end) - 1, _F(_F(one - brightness) * x_gap))
        intersect_y = _F(intersect_y + gradient)
        x_start += 1
    x_end = int(math.ceil(to_x))
    if from_x < _F(clip_right - one):
        y_end = _F(to_y + _F(gradient * _F(_F(x_end) - to_x)))
        x_gap = _F(_F(1 - x_end) + to_x)
        brightness = _F(y_end - _F(int(y_end)))
        if int(y_end) < y_end:
            put(x_end, int(y_end), _F(brightness * x_gap))
        put(x_end, int(y_end) - 1, _F(_F(one - brightness) * x_gap))
    for x in range(x_start, x_end):
        y = int(intersect_y)
        brightness = _F(_F(one - intersect_y) + _F(y))
        put(x, y - 1, brightness)
        if y < intersect_y:
            put(x, y, _F(one - brightness))
        intersect_y = _F(intersect_y + gradient)


# ----------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class Scene:
    """Everything about the picture that does not depend on the car's position, at one resolution."""

    height: int
    width: int
    scale_x: float
    scale_y: float
    k_x: float
    k_y: float
    background: np.ndarray  # (H, W) uint8 gray, surface rows (y up; flipped at the end), track only
    flag_box: tuple[int, int, int, int]  # y0, y1, x0, x1 (surface rows) of the flag's pixels
    flag_lut: np.ndarray  # (256, y1 - y0, x1 - x0) uint8: final gray for each gray below
    wheel_radius: int
    wheel_ring: list
    wheel_disc: tuple[np.ndarray, np.ndarray]

    @staticmethod
    @lru_cache(maxsize=8)
    def at(height: int, width: int) -> "Scene":
        return _build_scene(height, width)


def _build_scene(height: int, width: int) -> Scene:
    if height < 8 or width < 12:
        raise InputError(f"resolution must be at least 8 x 12, got {height} x {width}")
    world = MAX_POS - MIN_POS
    scale_x = width / world
    # same scale for y when the aspect is the scene's own 2:3 (exactly gymnasium's at 400 x 600)
    scale_y = scale_x if height * BASE_WIDTH == width * BASE_HEIGHT else height / (world * BASE_HEIGHT / BASE_WIDTH)
    k_x, k_y = width / BASE_WIDTH, height / BASE_HEIGHT
    bg = np.full((height, width), 255, dtype=np.uint8)
    xs = np.linspace(MIN_POS, MAX_POS, 100)
    _pygame_aalines(bg, (xs - MIN_POS) * scale_x, _height(xs) * scale_y)
    # the flag: vline, then aapolygon and filled_polygon of the triangle, drawn on RGB canvases
    fx = int((GOAL - MIN_POS) * scale_x)
    fy1 = int(_height(GOAL) * scale_y)
    fy2 = fy1 + int(50 * k_y)
    tri_x = np.array([[fx, fx, fx + int(25 * k_x)]])
    tri_y = np.array([[fy2, fy2 - int(10 * k_y), fy2 - int(5 * k_y)]])
    y0, y1 = max(min(fy1, int(tri_y.min())) - 1, 0), min(max(fy2, int(tri_y.max())) + 2, height)
    x0, x1 = max(fx - 1, 0), min(int(tri_x.max()) + 2, width)
    bh, bw = y1 - y0, x1 - x0
    canvas = np.repeat(np.arange(256, dtype=np.uint8)[:, None, None], bh * bw, axis=1).reshape(256, bh, bw)
    canvas = np.repeat(canvas[..., None], 3, axis=3)
    every = np.arange(256)
    pole = [(every, np.full(256, y - y0), np.full(256, fx - x0), np.full(256, 255)) for y in range(fy1, fy2 + 1)]
    edges = gfx_aaline(tri_x[0] - x0, tri_y[0] - y0, np.roll(tri_x[0], -1) - x0, np.roll(tri_y[0], -1) - y0)
    ring = _edge_order(edges, every)
    fill = gfx_filled_polygon_mask(tri_x - x0, tri_y - y0, np.zeros(1, np.int64), np.zeros(1, np.int64), bh, bw)[0]
    for ch in range(3):
        img = canvas[..., ch]
        for g in pole:
            blend(img, g, 0)
        for g in ring:
            blend(img, g, FLAG_RGB[ch])
        img[:, fill] = FLAG_RGB[ch]
    lut = to_gray(canvas)
    r = int(20 * k_y / 2.5)
    return Scene(height, width, scale_x, scale_y, k_x, k_y, bg, (y0, y1, x0, x1), lut, r, aacircle_groups(r), filled_circle_offsets(r))


def _edge_order(groups: list, frames: np.ndarray) -> list:
    """Re-order `gfx_aaline` groups of a polygon's edges (line e = edge e) edge by edge, as SDL_gfx draws
    them, replicated into every frame of `frames`."""
    n_edges = int(max((g[0].max(initial=-1) for g in groups), default=-1)) + 1
    out = []
    for e in range(n_edges):
        for g in groups:
            sel = g[0] == e
            m = int(sel.sum())
            if m:
                out.append((np.repeat(frames, m), np.tile(g[1][sel], len(frames)), np.tile(g[2][sel], len(frames)), np.tile(g[3][sel], len(frames))))
    return out


def _car_geometry(scene: Scene, p: np.ndarray):
    """Integer car vertices (N, 4) and wheel centres (N, 2), surface coordinates, as gymnasium computes them."""
    theta = np.fmod(np.cos(3 * p), 2 * math.pi)
    theta = np.where(theta < 0, theta + 2 * math.pi, theta)  # pygame's rotate_rad normalises to [0, 2 pi)
    s, c = np.sin(theta), np.cos(theta)
    cx = (p - MIN_POS) * scene.scale_x
    cy = 10 * scene.k_y + _height(p) * scene.scale_y
    hw, hh = 20 * scene.k_x, 20 * scene.k_y
    corners = ((-hw, 0.0), (-hw, hh), (hw, hh), (hw, 0.0))
    vx = np.stack([(c * a - s * b) + cx for a, b in corners], axis=1)
    vy = np.stack([(s * a + c * b) + cy for a, b in corners], axis=1)
    wheels = ((10 * scene.k_x, 0.0), (-10 * scene.k_x, 0.0))
    wx = np.stack([(c * a - s * b) + cx for a, b in wheels], axis=1)
    wy = np.stack([(s * a + c * b) + cy for a, b in wheels], axis=1)
    # Python's int() truncates toward zero (gfxdraw takes Sint16 via PyNumber_Long)
    return np.trunc(vx).astype(np.int64), np.trunc(vy).astype(np.int64), np.trunc(wx).astype(np.int64), np.trunc(wy).astype(np.int64)


def _draw_cars(scene: Scene, frames: np.ndarray, p: np.ndarray) -> None:
    vx, vy, wx, wy = _car_geometry(scene, p)
    draw_aapolygon(frames, vx, vy, 0)
    for w in range(2):
        draw_aacircle(frames, wx[:, w], wy[:, w], scene.wheel_ring, scene.wheel_disc, WHEEL_GRAY)


def render(positions, height: int = BASE_HEIGHT, width: int = BASE_WIDTH, chunk: int = 2048) -> np.ndarray:
    """Gray frames s(p) of the scene for every position: uint8 (N, height, width), row 0 at the top."""
    p = np.atleast_1d(np.asarray(positions, dtype=np.float64))
    if p.ndim != 1:
        raise InputError(f"render: positions must be a 1-d array, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise InputError("render: positions must be finite")
    scene = Scene.at(int(height), int(width))
    out = np.empty((p.shape[0], scene.height, scene.width), dtype=np.uint8)
    y0, y1, x0, x1 = scene.flag_box
    iy, ix = np.ogrid[0 : y1 - y0, 0 : x1 - x0]
    for start in range(0, p.shape[0], chunk):
        sl = slice(start, min(start + chunk, p.shape[0]))
        frames = np.repeat(scene.background[None], sl.stop - sl.start, axis=0)
        _draw_cars(scene, frames, p[sl])
        box = frames[:, y0:y1, x0:x1]
        frames[:, y0:y1, x0:x1] = scene.flag_lut[box, iy[None], ix[None]]
        out[sl] = frames[:, ::-1, :]  # pygame.transform.flip(surf, False, True)
    return out
