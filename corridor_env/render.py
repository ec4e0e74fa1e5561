"""Matplotlib rendering of the corridor env: aisle walls, ±d_safe band, reference path, robot body."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from corridor_env.footprint import body_points

if TYPE_CHECKING:
    from corridor_env.env import CorridorTrackingEnv


def body_corners(state: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corners (4, 2) of the body at ``state``: :func:`corridor_env.footprint.body_points`
    (the one definition of the body), in its ``CORNER_SIGNS`` order."""
    return np.array(body_points(float(state[0]), float(state[1]), float(state[2]), length, width,
                                math.cos, math.sin), dtype=np.float64)


def offset_curve(states: np.ndarray, heading: np.ndarray, offset: float) -> np.ndarray:
    """Points of the reference shifted by ``offset`` along the left normal of ``heading``."""
    return np.stack([states[:, 0] - offset * np.sin(heading),
                     states[:, 1] + offset * np.cos(heading)], axis=1)


class CorridorRenderer:
    """Draws the env's scene around the robot with matplotlib (Agg, or a window for ``human``)."""

    def __init__(self, env: CorridorTrackingEnv, human: bool = False, view: float = 3.0) -> None:
        import matplotlib

        self.env = env
        self.human = human
        self.view = view
        if human:
            import matplotlib.pyplot as plt

            self.fig, self.ax = plt.subplots(figsize=(5, 5))
            plt.ion()
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(5, 5), dpi=100)
            FigureCanvasAgg(self.fig)
            self.ax = self.fig.add_subplot(1, 1, 1)
        self._matplotlib = matplotlib

    def draw(self) -> np.ndarray | None:
        env = self.env
        p = env.params
        n = env.n_samples
        states, _ = env.reference_window(0, n)
        heading = env.error_headings(0, n)
        ax = self.ax
        ax.clear()
        for off, style in ((p.aisle_width / 2, "k-"), (-p.aisle_width / 2, "k-"),
                           (p.d_safe, "g--"), (-p.d_safe, "g--")):
            pts = offset_curve(states, heading, off)
            ax.plot(pts[:, 0], pts[:, 1], style, lw=1.5 if style == "k-" else 1.0)
        ax.plot(states[:, 0], states[:, 1], color="tab:blue", lw=0.8, label="reference")
        X = env.state
        corners = body_corners(X, p.robot_length, p.robot_width)
        ax.fill(corners[:, 0], corners[:, 1], color="tab:orange", alpha=0.5)
        ax.arrow(X[0], X[1], 0.5 * math.cos(X[2]), 0.5 * math.sin(X[2]), width=0.02,
                 color="tab:red")
        ref = states[min(env.k, n - 1)]
        ax.plot(ref[0], ref[1], "bo", ms=3)
        ax.set_xlim(X[0] - self.view, X[0] + self.view)
        ax.set_ylim(X[1] - self.view, X[1] + self.view)
        ax.set_aspect("equal")
        ax.set_title(f"{env.scenario.name}  t = {env.k * p.dt:.2f} s")
        self.fig.canvas.draw()
        if self.human:
            import matplotlib.pyplot as plt

            plt.pause(1.0 / env.metadata["render_fps"])
            return None
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return buf[:, :, :3].copy()

    def close(self) -> None:
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
