"""Drawing the orbit plane for ``render()``: a small NumPy rasterizer, no plotting dependency.

``rgb_array`` frames are drawn here with NumPy alone, so rendering works wherever the core
installs. ``human`` mode shows the same frames in a Matplotlib window (an optional dependency,
imported only then).

Colours: Earth blue, initial orbit grey, final orbit green, reference trajectory yellow, the path
flown white, the spacecraft red and its thrust vector orange (length proportional to |u|).
"""

from __future__ import annotations

import numpy as np

from orbit_env.constants import R_EARTH
from orbit_env.kepler import elements_from_polar, kepler_propagate, polar_to_cartesian

FRAME_SIZE = 480
_BACKGROUND = (12, 14, 28)
_EARTH = (40, 90, 200)
_INITIAL = (130, 130, 130)
_FINAL = (60, 200, 90)
_REFERENCE = (235, 210, 60)
_PATH = (250, 250, 250)
_CRAFT = (235, 60, 50)
_THRUST = (255, 150, 40)


class OrbitRenderer:
    """Draws one scenario's orbit plane; the static layer (Earth, orbits) is drawn once."""

    def __init__(self, scenario, reference, *, human: bool = False, size: int = FRAME_SIZE):
        self.scenario = scenario
        self.size = size
        initial = _orbit_points(scenario.initial_state, scenario.mu, scenario.t_end)
        final = _orbit_points(scenario.target_state, scenario.mu, scenario.t_end)
        reference_xy, _ = polar_to_cartesian(reference.state(np.linspace(0.0, scenario.t_f, 400)))
        extent = 1.15 * max(np.abs(np.concatenate([initial, final, reference_xy])).max(), R_EARTH)
        self._scale = (size / 2 - 4) / extent
        self._thrust_length = 0.15 * extent / scenario.thrust_limit
        frame = np.empty((size, size, 3), dtype=np.uint8)
        frame[:] = _BACKGROUND
        self._disk(frame, np.zeros(2), R_EARTH, _EARTH)
        self._polyline(frame, initial, _INITIAL)
        self._polyline(frame, final, _FINAL)
        self._polyline(frame, reference_xy, _REFERENCE)
        self._static = frame
        self._human = human
        self._figure = None

    def _pixels(self, xy: np.ndarray) -> np.ndarray:
        """World km (x right, y up) to integer pixel (row, column)."""
        centre = self.size / 2
        return np.stack([centre - xy[..., 1] * self._scale, centre + xy[..., 0] * self._scale], axis=-1)

    def _polyline(self, frame: np.ndarray, xy: np.ndarray, colour, thickness: int = 1) -> None:
        if len(xy) == 0:
            return
        pts = self._pixels(np.asarray(xy, dtype=float))
        if len(pts) > 1:
            seg = np.diff(pts, axis=0)
            counts = np.maximum(1, np.ceil(np.abs(seg).max(axis=1) * 2).astype(int))
            starts = np.repeat(pts[:-1], counts, axis=0)
            fractions = np.concatenate([np.arange(c) / c for c in counts])
            pts = np.concatenate([starts + np.repeat(seg, counts, axis=0) * fractions[:, None], pts[-1:]])
        self._stamp(frame, pts, colour, thickness)

    def _stamp(self, frame, pts, colour, thickness):
        rows = np.rint(pts[:, 0]).astype(int)
        cols = np.rint(pts[:, 1]).astype(int)
        for dr in range(-(thickness // 2), thickness // 2 + 1):
            for dc in range(-(thickness // 2), thickness // 2 + 1):
                rr, cc = rows + dr, cols + dc
                keep = (rr >= 0) & (rr < self.size) & (cc >= 0) & (cc < self.size)
                frame[rr[keep], cc[keep]] = colour

    def _disk(self, frame, centre_xy, radius_km, colour) -> None:
        grid = np.arange(self.size)
        centre = self._pixels(centre_xy)
        radius = radius_km * self._scale
        inside = (grid[:, None] - centre[0]) ** 2 + (grid[None, :] - centre[1]) ** 2 <= radius**2
        frame[inside] = colour

    def draw(self, path_states, state, thrust) -> np.ndarray:
        """An RGB frame (size, size, 3) uint8 of the static layer plus the path, craft and thrust."""
        frame = self._static.copy()
        path_xy, _ = polar_to_cartesian(np.asarray(path_states, dtype=float))
        self._polyline(frame, path_xy, _PATH)
        position, _ = polar_to_cartesian(np.asarray(state, dtype=float))
        u_r, u_theta = thrust
        theta = float(state[1])
        thrust_xy = np.array([u_r * np.cos(theta) - u_theta * np.sin(theta),
                              u_r * np.sin(theta) + u_theta * np.cos(theta)])
        if np.any(thrust_xy):
            self._polyline(frame, np.array([position, position + thrust_xy * self._thrust_length]), _THRUST, 2)
        self._stamp(frame, self._pixels(position[None, :]), _CRAFT, 5)
        return frame

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Display ``frame`` in a Matplotlib window (``human`` render mode)."""
        try:
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise ImportError("render_mode='human' needs matplotlib: pip install 'orbit-env[plots]'") from exc
        if self._figure is None:
            plt.ion()
            self._figure, axes = plt.subplots(figsize=(6, 6))
            axes.set_axis_off()
            self._image = axes.imshow(frame)
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(1.0 / fps)

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
            self._figure = None


def _orbit_points(state, mu: float, horizon: float, count: int = 400) -> np.ndarray:
    """Cartesian points (km) along the conic through ``state``: one period, or ``horizon`` if open."""
    elements = elements_from_polar(state, mu)
    span = elements.period if elements.a > 0 else horizon
    xy, _ = polar_to_cartesian(kepler_propagate(state, np.linspace(0.0, span, count), mu))
    return xy
