"""Matplotlib rendering of the corridor scene: aisle walls, ±d_safe band, reference path, robot body
(lines in the figures' style, ``corridor_env.figure_style``).

The renderer is built from the robot parameters and the reference (states and the error
headings of the corridor, e.g. ``env.reference_window(0, n)[0]`` and ``env.error_headings(0, n)``)
and draws one frame per ``draw(state, k)``; it knows nothing of the env.
"""

from __future__ import annotations

import math

import numpy as np

from corridor_env import figure_style as style
from corridor_env.footprint import body_points
from corridor_env.geometry import offset_curve
from corridor_env.params import RobotParams

__all__ = ["CorridorRenderer", "body_corners"]


def body_corners(state: np.ndarray, length: float, width: float) -> np.ndarray:
    """Corners (4, 2) of the body at ``state``: :func:`corridor_env.footprint.body_points`
    (the one definition of the body), in its ``CORNER_SIGNS`` order."""
    return np.array(body_points(float(state[0]), float(state[1]), float(state[2]), length, width,
                                math.cos, math.sin), dtype=np.float64)


class CorridorRenderer:
    """Draws the scene around the robot with matplotlib (Agg, or a window for ``human``).

    ``params``: the robot (body size, aisle width, d_safe, T_s); ``ref_states``: the episode's
    reference states (n, >=2); ``headings``: the corridor's error headings at those samples (chord
    or tangent); ``title``: text before the time in the frame title; ``human``: draw into a window
    (``plt.pause``) instead of returning RGB arrays; ``view``: half width of the view around the
    robot, m; ``fps``: frame rate of the ``human`` window.
    """

    def __init__(self, params: RobotParams, ref_states: np.ndarray, headings: np.ndarray, *,
                 title: str = "", human: bool = False, view: float = 3.0, fps: float = 20.0) -> None:
        import matplotlib

        states = np.asarray(ref_states, dtype=np.float64)
        heading = np.asarray(headings, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] < 2 or len(states) < 1:
            raise ValueError(f"ref_states must have shape (n, >=2) with n >= 1, got {states.shape}")
        if heading.shape != (len(states),):
            raise ValueError(f"headings must have shape ({len(states)},), got {heading.shape}")
        self.params = params
        self.ref_states = states
        self.headings = heading
        self.title = title
        self.human = human
        self.view = view
        self.fps = fps
        # The static lines, computed once: aisle walls and the corridor band.
        self._bands = [(offset_curve(states, heading, off), kind)
                       for off, kind in ((params.aisle_width / 2, "wall"), (-params.aisle_width / 2, "wall"),
                                         (params.d_safe, "d_safe"), (-params.d_safe, "d_safe"))]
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

    def draw(self, state: np.ndarray, k: int) -> np.ndarray | None:
        """One frame of the robot at ``state`` (x, y, theta, ...) at sample ``k``: an RGB array
        (H, W, 3) uint8, or None in ``human`` mode."""
        p = self.params
        states = self.ref_states
        n = len(states)
        ax = self.ax
        ax.clear()
        for pts, kind in self._bands:
            ax.plot(pts[:, 0], pts[:, 1], **style.line(kind, label=None))
        ax.plot(states[:, 0], states[:, 1], **style.line("reference"))
        X = np.asarray(state, dtype=np.float64)
        corners = body_corners(X, p.robot_length, p.robot_width)
        ax.fill(corners[:, 0], corners[:, 1], color="tab:orange", alpha=0.5)
        ax.arrow(X[0], X[1], 0.5 * math.cos(X[2]), 0.5 * math.sin(X[2]), width=0.02,
                 color="tab:red")
        ref = states[min(int(k), n - 1)]
        ax.plot(ref[0], ref[1], "o", color=style.LINES["reference"]["color"], ms=3)
        ax.set_xlim(X[0] - self.view, X[0] + self.view)
        ax.set_ylim(X[1] - self.view, X[1] + self.view)
        ax.set_aspect("equal")
        ax.set_xlabel(style.axis_label("x"))
        ax.set_ylabel(style.axis_label("y"))
        ax.set_title(f"{self.title}  t = {int(k) * p.dt:.2f} s")
        self.fig.canvas.draw()
        if self.human:
            import matplotlib.pyplot as plt

            plt.pause(1.0 / self.fps)
            return None
        buf = np.asarray(self.fig.canvas.buffer_rgba())
        return buf[:, :, :3].copy()

    def close(self) -> None:
        """Close the window (``human`` mode)."""
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
