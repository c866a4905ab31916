"""The paper's Figure 5 view as an RGB array: every UAV's track so far in the world frame,
the leader's band (d1 and d2 around its newest position), without a plotting library."""

import numpy as np

SIZE = 480
LEADER = (30, 30, 30)
FOLLOWERS = [(31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (23, 190, 207)]
BAND = (170, 170, 170)


def _line(img, x0, y0, x1, y1, colour):
    n = int(max(abs(x1 - x0), abs(y1 - y0))) + 1
    xs = np.linspace(x0, x1, n).round().astype(int)
    ys = np.linspace(y0, y1, n).round().astype(int)
    ok = (xs >= 0) & (xs < SIZE) & (ys >= 0) & (ys < SIZE)
    img[ys[ok], xs[ok]] = colour


def draw_flight(track, band):
    """track: (T, U, 4) of (x, y, psi, phi), the leader first; band: (d1, d2) in metres."""
    img = np.full((SIZE, SIZE, 3), 255, dtype=np.uint8)
    xy = track[:, :, :2]
    d2 = band[1]
    lo = xy.reshape(-1, 2).min(axis=0) - d2
    hi = xy.reshape(-1, 2).max(axis=0) + d2
    span = float(max(hi - lo)) or 1.0
    scale = (SIZE - 20) / span
    centre = (lo + hi) / 2

    def px(p):
        # East to the right, north up.
        return 10 + (SIZE - 20) / 2 + (p[..., 1] - centre[1]) * scale, SIZE / 2 - (p[..., 0] - centre[0]) * scale

    lx, ly = px(xy[-1, 0])
    t = np.linspace(0, 2 * np.pi, 256)
    for r in band:
        xs, ys = lx + r * scale * np.cos(t), ly + r * scale * np.sin(t)
        for i in range(len(t) - 1):
            _line(img, xs[i], ys[i], xs[i + 1], ys[i + 1], BAND)
    for u in range(xy.shape[1]):
        colour = LEADER if u == 0 else FOLLOWERS[(u - 1) % len(FOLLOWERS)]
        x, y = px(xy[:, u])
        for i in range(len(x) - 1):
            _line(img, x[i], y[i], x[i + 1], y[i + 1], colour)
        cx, cy = int(round(x[-1])), int(round(y[-1]))
        img[max(cy - 3, 0) : cy + 4, max(cx - 3, 0) : cx + 4] = colour
    return img
