"""SDL_gfx / pygame.gfxdraw drawing primitives in numpy, pixel for pixel, batched over frames.

What: the operations gymnasium's classic-control renderers call, as numpy: `gfx_aaline` (SDL_gfx
  `_aalineColor`, 8-bit error accumulator), `gfx_filled_polygon_mask` (`filledPolygonColorMT`, 16.16
  fixed-point scanlines), `aacircle_groups` / `filled_circle_offsets` (`aaellipseColor`,
  `filledCircleColor`), `blend` (`_putPixelAlpha` at 32 bpp: new = old + ((colour - old) * alpha >> 8),
  alpha = 255 * weight >> 8, per channel), and the two compositions the scenes use:
  `draw_aapolygon` (aapolygon + filled_polygon) and `draw_aacircle` (aacircle + filled_circle).
  `to_gray` is PIL's RGB -> L. Used by sdcp.mountain_car.render and sdcp.pendulum.render.
Inputs: integer vertices/centres (callers truncate as gymnasium's int() does); one channel per call
  (blending is per channel, so an RGB scene is drawn channel by channel with the same operations).
Known deviation: pixels outside the surface are dropped instead of clipping the line geometrically.
Source: pygame 2.6.1 src_c/SDL_gfx/SDL_gfxPrimitives.c.
"""

from __future__ import annotations

import math

import numpy as np


def to_gray(rgb: np.ndarray) -> np.ndarray:
    """PIL's RGB -> L conversion (ITU-R 601-2 luma, fixed point, rounded): uint8 (..., 3) -> (...)."""
    rgb = rgb.astype(np.int64)
    return ((rgb[..., 0] * 19595 + rgb[..., 1] * 38470 + rgb[..., 2] * 7471 + 0x8000) >> 16).astype(np.uint8)


# ----------------------------------------------------------------------------- pixel operations
# An operation group is (frame index n, row y, column x, alpha) arrays with distinct (n, y, x);
# groups are applied in drawing order. alpha 255 sets the colour, smaller alphas blend.


def blend(img: np.ndarray, group, colour: int) -> None:
    n, y, x, a = group
    h, w = img.shape[-2:]
    keep = (y >= 0) & (y < h) & (x >= 0) & (x < w) & (a > 0)
    n, y, x, a = n[keep], y[keep], x[keep], a[keep].astype(np.int32)
    old = img[n, y, x].astype(np.int32)
    new = np.where(a == 255, colour, old + (((colour - old) * a) >> 8))
    img[n, y, x] = new.astype(img.dtype)


def gfx_aaline(x1, y1, x2, y2) -> list[tuple]:
    """SDL_gfx `_aalineColor(..., draw_endpoint=0)` for integer endpoints, vectorised over lines.

    Returns operation groups in drawing order (see above); line j draws into frame j."""
    x1, y1, x2, y2 = (np.asarray(v, dtype=np.int64) for v in (x1, y1, x2, y2))
    n_lines = x1.shape[0]
    idx = np.arange(n_lines)
    swap = y1 > y2
    xx0, yy0 = np.where(swap, x2, x1), np.where(swap, y2, y1)
    xx1, yy1 = np.where(swap, x1, x2), np.where(swap, y1, y2)
    dx, dy = xx1 - xx0, yy1 - yy0
    groups = []
    vertical = dx == 0
    horizontal = (dy == 0) & ~vertical
    general = ~vertical & ~horizontal
    full = np.full_like(idx, 255)
    # vertical: vlineColor(x1, yy0, yy0 + dy) (a point when dy == 0); horizontal: hlineColor(xx0, xx0 + dx)
    span = int(max(dy[vertical].max(initial=0), np.abs(dx[horizontal]).max(initial=0)))
    for k in range(span + 1):
        sel = vertical & (k <= dy)
        groups.append((idx[sel], yy0[sel] + k, x1[sel], full[sel]))
        lo = np.minimum(xx0, xx0 + dx)
        sel = horizontal & (k <= np.abs(dx))
        groups.append((idx[sel], y1[sel], lo[sel] + k, full[sel]))
    # general case: the initial pixel in full colour, then pairs weighted by the error accumulator
    groups.append((idx[general], y1[general], x1[general], full[general]))
    xdir = np.where(dx >= 0, 1, -1)
    adx = np.abs(dx)
    ymajor = dy > adx
    num, den = np.where(ymajor, adx, dy), np.where(ymajor, dy, adx)
    den_safe = np.where(general, den, 1)
    # erradj = ((num << 16) / den) << 16 as C ints, stored in a Uint32: num == den gives 2^32 -> 0
    erradj = (((num << 16) // den_safe) << 16) & 0xFFFFFFFF
    steps = np.where(general, den - 1, 0)
    kmax = int(steps.max(initial=0))
    if kmax > 0:
        k = np.arange(1, kmax + 1)[None, :]
        acc = k * erradj[:, None]
        rolls = np.where(erradj[:, None] == 0, k, acc >> 32)  # accumulator rollovers so far
        wgt = (acc & 0xFFFFFFFF) >> 24
        main_a, pair_a = (255 * (255 - wgt)) >> 8, (255 * wgt) >> 8
        ym = ymajor[:, None]
        main_x = np.where(ym, xx0[:, None] + rolls * xdir[:, None], xx0[:, None] + k * xdir[:, None])
        main_y = np.where(ym, yy0[:, None] + k, yy0[:, None] + rolls)
        pair_x = np.where(ym, main_x + xdir[:, None], main_x)
        pair_y = np.where(ym, main_y, main_y + 1)
        valid = k <= steps[:, None]
        nn = np.broadcast_to(idx[:, None], valid.shape)
        groups.append(
            (
                np.concatenate([nn[valid], nn[valid]]),
                np.concatenate([main_y[valid], pair_y[valid]]),
                np.concatenate([main_x[valid], pair_x[valid]]),
                np.concatenate([main_a[valid], pair_a[valid]]),
            )
        )
    return groups


def gfx_filled_polygon_mask(vx: np.ndarray, vy: np.ndarray, x0: np.ndarray, y0: np.ndarray, win_h: int, win_w: int) -> np.ndarray:
    """SDL_gfx `filledPolygonColorMT` coverage, vectorised: vertices (N, V) int -> bool (N, win_h, win_w)
    over the window whose top-left pixel is (x0, y0) per polygon."""
    n, nv = vx.shape
    rows = y0[:, None] + np.arange(win_h)[None, :]  # (N, R)
    miny, maxy = vy.min(axis=1), vy.max(axis=1)
    ints = []
    for i in range(nv):
        a, b = (nv - 1, 0) if i == 0 else (i - 1, i)
        ya, yb, xa, xb = vy[:, a], vy[:, b], vx[:, a], vx[:, b]
        up = ya < yb
        y1, y2 = np.where(up, ya, yb)[:, None], np.where(up, yb, ya)[:, None]
        x1, x2 = np.where(up, xa, xb)[:, None], np.where(up, xb, xa)[:, None]
        flat = (ya == yb)[:, None]
        hit = ((rows >= y1) & (rows < y2)) | ((rows == maxy[:, None]) & (rows > y1) & (rows <= y2))
        hit &= ~flat & (rows >= miny[:, None]) & (rows <= maxy[:, None])
        dy_safe = np.where(flat, 1, y2 - y1)
        v = ((65536 * (rows - y1)) // dy_safe) * (x2 - x1) + 65536 * x1
        ints.append(np.where(hit, v, np.iinfo(np.int64).max))
    ints = np.sort(np.stack(ints, axis=2), axis=2)  # (N, R, V); misses sort last
    cols = x0[:, None, None] + np.arange(win_w)[None, None, :]
    mask = np.zeros((n, win_h, win_w), dtype=bool)
    big = np.iinfo(np.int64).max
    for i in range(0, nv - 1, 2):
        lo, hi = ints[:, :, i], ints[:, :, i + 1]
        ok = (lo != big) & (hi != big)
        xa = lo + 1
        xa = (xa >> 16) + ((xa & 32768) >> 15)
        xb = hi - 1
        xb = (xb >> 16) + ((xb & 32768) >> 15)
        left, right = np.minimum(xa, xb), np.maximum(xa, xb)  # hlineColor swaps reversed ends
        mask |= ok[:, :, None] & (cols >= left[:, :, None]) & (cols <= right[:, :, None])
    return mask


def aacircle_groups(r: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """SDL_gfx `aaellipseColor(x, y, r, r)` as (dy, dx, alpha) groups relative to the centre, in order,
    split where a pixel repeats (later operations blend over earlier ones)."""
    ops: list[tuple[int, int, int]] = []

    def put(x, y, weight=None):
        ops.append((y, x, 255 if weight is None else (255 * weight) >> 8))

    if r == 0:
        return [(np.zeros(1, np.int64), np.zeros(1, np.int64), np.full(1, 255))]
    a2 = b2 = r * r
    ds, dt = 2 * a2, 2 * b2
    sab = math.sqrt(a2 + b2)
    dxt = int(np.rint(a2 / sab))
    t, s, d = 0, -2 * a2 * r, 0
    xp, yp = 0, -r
    for px, py in ((xp, yp), (-xp, yp), (xp, -yp), (-xp, -yp)):
        put(px, py)

    def weights(num, den):
        cp = 1.0 if den == 0 else min(float(np.float32(abs(num)) / np.float32(abs(den))), 1.0)
        w = int(np.float32(cp) * np.float32(255))
        return w, 255 - w

    for _ in range(dxt):
        xp -= 1
        d += t - b2
        if d >= 0:
            ys = yp - 1
        elif d - s - a2 > 0:
            if 2 * d - s - a2 >= 0:
                ys = yp + 1
            else:
                ys = yp
                yp += 1
                d -= s + a2
                s += ds
        else:
            yp += 1
            ys = yp + 1
            d -= s + a2
            s += ds
        t -= dt
        w, iw = weights(d, s)
        for px, py, ww in ((xp, yp, iw), (-xp, yp, iw), (xp, ys, w), (-xp, ys, w), (xp, -yp, iw), (-xp, -yp, iw), (xp, -ys, w), (-xp, -ys, w)):
            put(px, py, ww)
    dyt = int(np.rint(b2 / sab))
    for _ in range(dyt):
        yp += 1
        d -= s + a2
        if d <= 0:
            xs = xp + 1
        elif d + t - b2 < 0:
            if 2 * d + t - b2 <= 0:
                xs = xp - 1
            else:
                xs = xp
                xp -= 1
                d += t - b2
                t -= dt
        else:
            xp -= 1
            xs = xp - 1
            d += t - b2
            t -= dt
        s += ds
        w, iw = weights(d, t)
        for px, py, ww in ((xp, yp, iw), (-xp, yp, iw), (xp, -yp, iw), (-xp, -yp, iw), (xs, yp, w), (-xs, yp, w), (xs, -yp, w), (-xs, -yp, w)):
            put(px, py, ww)
    groups, current, seen = [], [], set()
    for op in ops:
        if (op[0], op[1]) in seen:
            groups.append(current)
            current, seen = [], set()
        current.append(op)
        seen.add((op[0], op[1]))
    groups.append(current)
    return [tuple(np.array(c, dtype=np.int64) for c in zip(*g)) for g in groups]


def filled_circle_offsets(r: int) -> tuple[np.ndarray, np.ndarray]:
    """SDL_gfx `filledCircleColor` coverage as (dy, dx) offsets (midpoint circle, horizontal spans)."""
    if r == 0:
        return np.zeros(1, np.int64), np.zeros(1, np.int64)
    pix = set()

    def hline(xa, xb, y):
        for x in range(min(xa, xb), max(xa, xb) + 1):
            pix.add((y, x))

    cx, cy, ocx, ocy = 0, r, -1, -1
    df, d_e, d_se = 1 - r, 3, -2 * r + 5
    while True:
        if ocy != cy:
            if cy > 0:
                hline(-cx, cx, cy)
                hline(-cx, cx, -cy)
            else:
                hline(-cx, cx, 0)
            ocy = cy
        if ocx != cx:
            if cx != cy:
                if cx > 0:
                    hline(-cy, cy, -cx)
                    hline(-cy, cy, cx)
                else:
                    hline(-cy, cy, 0)
            ocx = cx
        if df < 0:
            df += d_e
            d_e += 2
            d_se += 2
        else:
            df += d_se
            d_e += 2
            d_se += 4
            cy -= 1
        cx += 1
        if cx > cy:
            break
    dy, dx = zip(*sorted(pix))
    return np.array(dy, dtype=np.int64), np.array(dx, dtype=np.int64)


def draw_aapolygon(frames: np.ndarray, vx: np.ndarray, vy: np.ndarray, colour: int) -> None:
    """gfxdraw.aapolygon then filled_polygon of polygon j (int vertices (N, V)) into frames[j], one channel."""
    nv = vx.shape[1]
    for e in range(nv):  # the edges one after another (SDL_gfx order), each vectorised over frames
        f = (e + 1) % nv
        for g in gfx_aaline(vx[:, e], vy[:, e], vx[:, f], vy[:, f]):
            blend(frames, g, colour)
    x0, y0 = vx.min(axis=1), vy.min(axis=1)
    win_w, win_h = int((vx.max(axis=1) - x0).max()) + 1, int((vy.max(axis=1) - y0).max()) + 1
    mask = gfx_filled_polygon_mask(vx, vy, x0, y0, win_h, win_w)
    nn, rr, cc = np.nonzero(mask)
    blend(frames, (nn, y0[nn] + rr, x0[nn] + cc, np.full_like(nn, 255)), colour)


def draw_aacircle(frames: np.ndarray, cx: np.ndarray, cy: np.ndarray, ring: list, disc: tuple, colour: int) -> None:
    """gfxdraw.aacircle then filled_circle of radius r centred at (cx[j], cy[j]) into frames[j], one channel;
    `ring` = aacircle_groups(r), `disc` = filled_circle_offsets(r)."""
    n = cx.shape[0]
    idx = np.arange(n)
    for gy, gx, ga in ring:
        m = gy.shape[0]
        blend(frames, (np.repeat(idx, m), np.repeat(cy, m) + np.tile(gy, n), np.repeat(cx, m) + np.tile(gx, n), np.tile(ga, n)), colour)
    ddy, ddx = disc
    m = ddy.shape[0]
    blend(frames, (np.repeat(idx, m), np.repeat(cy, m) + np.tile(ddy, n), np.repeat(cx, m) + np.tile(ddx, n), np.full(n * m, 255)), colour)
