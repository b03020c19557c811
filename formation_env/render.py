"""Top-down frames like the paper's figures, drawn with numpy alone (no plotting library).

``draw_frame`` returns an ``(H, W, 3)`` uint8 image: obstacles in grey (their contact ring, the
obstacle grown by the quadrotor radius, in light grey), the leader's path, the slot targets as
rings, trails, and the quadrotors as coloured discs. ``human`` mode shows these frames in a
matplotlib window (the ``figures`` extra).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

PALETTE = np.array([
    [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
], dtype=np.uint8)


class _Canvas:
    def __init__(self, bounds: NDArray, width: int):
        (x0, x1), (y0, y1) = bounds[0], bounds[1]
        self.x0, self.y1 = x0, y1
        self.scale = width / (x1 - x0)
        self.h = max(int(round((y1 - y0) * self.scale)), 1)
        self.w = width
        self.img = np.full((self.h, self.w, 3), 255, dtype=np.uint8)
        yy, xx = np.mgrid[0 : self.h, 0 : self.w]
        self.xs = self.x0 + (xx + 0.5) / self.scale
        self.ys = self.y1 - (yy + 0.5) / self.scale

    def disc(self, x: float, y: float, r: float, color, min_px: float = 0.0) -> None:
        r = max(r, min_px / self.scale)
        self._fill((self.xs - x) ** 2 + (self.ys - y) ** 2 <= r * r, color)

    def ring(self, x: float, y: float, r: float, color, width_px: float = 1.5) -> None:
        d = np.sqrt((self.xs - x) ** 2 + (self.ys - y) ** 2)
        self._fill(np.abs(d - r) <= width_px / self.scale / 2, color)

    def points(self, xy: NDArray, color, size_px: int = 1) -> None:
        if len(xy) == 0:
            return
        col = ((xy[:, 0] - self.x0) * self.scale).astype(int)
        row = ((self.y1 - xy[:, 1]) * self.scale).astype(int)
        for dr in range(-(size_px // 2), size_px // 2 + 1):
            for dc in range(-(size_px // 2), size_px // 2 + 1):
                r, c = row + dr, col + dc
                ok = (r >= 0) & (r < self.h) & (c >= 0) & (c < self.w)
                self.img[r[ok], c[ok]] = color

    def _fill(self, mask: NDArray, color) -> None:
        self.img[mask] = color


def draw_frame(
    bounds: NDArray,
    positions: NDArray,
    alive: NDArray,
    slots: NDArray,
    obstacles: NDArray,
    obstacle_mask: NDArray,
    quad_radius: float,
    path_xy: NDArray,
    trails: NDArray | None = None,
    width: int = 640,
) -> NDArray[np.uint8]:
    """One top-down frame. ``positions``, ``slots`` (N, 3); ``obstacles`` (M, 3); ``trails`` (T, N, 3)."""
    cv = _Canvas(bounds, width)
    cv.points(path_xy, (170, 170, 170))
    for (x, y, r), ok in zip(obstacles, obstacle_mask):
        if ok:
            cv.disc(x, y, r + quad_radius, (225, 225, 225))
            cv.disc(x, y, r, (90, 90, 90))
    n = len(positions)
    if trails is not None and len(trails):
        for i in range(n):
            cv.points(trails[:, i, :2], PALETTE[i % len(PALETTE)] // 2 + 127)
    for i in range(n):
        color = PALETTE[i % len(PALETTE)]
        cv.ring(slots[i, 0], slots[i, 1], quad_radius, color)
        if alive[i]:
            cv.disc(positions[i, 0], positions[i, 1], quad_radius, color, min_px=3)
        else:  # a crashed quadrotor: a dark cross where it ended
            cv.disc(positions[i, 0], positions[i, 1], quad_radius * 0.5, (0, 0, 0), min_px=3)
    return cv.img


def core_frame(core, env: int = 0, trail: NDArray | None = None, width: int = 640) -> NDArray[np.uint8]:
    """The frame of environment ``env`` of a :class:`formation_env.core.FormationCore`."""
    cfg = core.config
    slots, _ = core.slots()
    return draw_frame(cfg.bounds.as_array(), core.state[env, :, 0:3], core.alive[env], slots[env],
                      core.obstacles[env], core.obstacle_mask[env], cfg.quad_radius,
                      path_samples(core.path, cfg.episode_seconds), trail, width)


def path_samples(path, t_end: float, num: int = 400) -> NDArray:
    """Points (num, 2) along a leader path up to ``t_end`` (or one lap of a closed path)."""
    horizon = path.duration if np.isfinite(path.duration) else t_end
    return path.position(np.linspace(0.0, max(horizon, 1e-9), num))


class HumanViewer:
    """A matplotlib window that shows frames as they come."""

    def __init__(self, fps: float):
        try:
            import matplotlib.pyplot as plt
        except ImportError as e:  # pragma: no cover - depends on the install
            raise ImportError('render_mode="human" needs matplotlib: pip install "formation_env[figures]"') from e
        self._plt = plt
        self.fps = fps
        self.fig = None
        self.im = None

    def show(self, frame: NDArray[np.uint8]) -> None:
        plt = self._plt
        if self.fig is None or not plt.fignum_exists(self.fig.number):
            self.fig, ax = plt.subplots(figsize=(8, 8 * frame.shape[0] / frame.shape[1]))
            ax.set_axis_off()
            self.im = ax.imshow(frame)
            self.fig.tight_layout()
        else:
            self.im.set_data(frame)
        self.fig.canvas.draw_idle()
        if plt.get_backend().lower() != "agg":
            plt.pause(1.0 / self.fps)

    def close(self) -> None:
        if self.fig is not None:
            self._plt.close(self.fig)
            self.fig = None


class RenderMixin:
    """``render()`` and ``close()`` for an env holding ``core`` (a batch of one), ``render_mode``,
    ``metadata["render_fps"]`` and ``_trail`` (a list of (N, 3) positions)."""

    _viewer: HumanViewer | None = None

    def render(self):
        if self.render_mode is None:
            return None
        frame = core_frame(self.core, 0, np.asarray(self._trail) if self._trail else None)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = HumanViewer(self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
