"""Matplotlib 3-D renderer for the UAV with a rod-suspended payload in wind.

Pure drawing: it reads a state vector and never touches the physics. The inertial frame (i, j, k)
has k pointing down, so the picture plots altitude -z upwards. The y axis is drawn reversed so that
the plotted axes (x, y, -z) form a proper rotation of the inertial frame: the picture is the world
as a camera would see it, not its mirror image (plotting (x, y, -z) on ordinary axes would flip
the handedness and show rolls and yaws turning the wrong way).

``"rgb_array"`` draws on a private ``Figure`` with an Agg canvas (no pyplot global state), so it
runs headless and any number of environments can render at once. ``"human"`` opens a pyplot
window; when pyplot's backend cannot show one (no display), it warns once and keeps drawing
off-screen, so an environment made with ``render_mode="human"`` still runs.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .dynamics import rotation_matrix
from .state import ALPHA, ATT, BETA, N_STATE, POS

__all__ = ["Renderer"]

RENDER_MODES = ("rgb_array", "human")

_DPI = 100
_ROTOR_RADIUS_FRACTION = 0.45  # rotor disc radius as a fraction of the arm length
_ROTOR_CIRCLE_POINTS = 17  # closed polygon: first point repeated
# Wind arrow lengths and placement, as fractions of view_radius: the arrow grows by 0.15 per m/s
# up to 1.2 (reached at 8 m/s; the label keeps the true speed), centred 0.8 above the view centre.
_WIND_ARROW_SCALE_FRACTION = 0.15  # [s/m]
_WIND_ARROW_MAX_FRACTION = 1.2
_WIND_ANCHOR_ALTITUDE_FRACTION = 0.8
_ELEVATION_DEG = 20.0
_AZIMUTH_DEG = -60.0
_AXES_ZOOM = 1.05  # fill more of the figure than matplotlib's default 3-D box


def _to_plot(points: np.ndarray) -> np.ndarray:
    """Map inertial points (..., 3) with k down to plot coordinates (x, y, altitude = -z)."""
    return points * np.array([1.0, 1.0, -1.0])


class Renderer:
    """Draws the UAV, rod, payload, reference, trail and wind arrow in a 3-D view.

    The figure, axes and artists are made once and only their data change per frame. The view is
    a cube of half-width ``view_radius`` centred horizontally on the UAV and vertically half a rod
    below it (halfway to the payload at rest), so the whole vehicle stays in view and the scale
    never changes between frames.

    Args:
        mode: ``"rgb_array"`` (``draw`` returns an image) or ``"human"`` (``draw`` updates a window).
        width: image width [px].
        height: image height [px].
        arm_length: distance from the UAV centre to each rotor, drawn to scale [m].
        view_radius: half-width of the viewed cube [m].

    Raises:
        ValueError: for an unknown mode or a non-positive size, arm length or view radius.
    """

    def __init__(
        self,
        mode: str,
        width: int = 640,
        height: int = 480,
        arm_length: float = 0.25,
        view_radius: float = 4.0,
    ) -> None:
        if mode not in RENDER_MODES:
            raise ValueError(f"render mode must be one of {RENDER_MODES}, got {mode!r}")
        if int(width) <= 0 or int(height) <= 0:
            raise ValueError(f"width and height must be positive, got {width}x{height}")
        if not arm_length > 0.0 or not view_radius > 0.0:
            raise ValueError(f"arm_length and view_radius must be > 0, got {arm_length} and {view_radius}")
        self.mode = mode
        self.width = int(width)
        self.height = int(height)
        self.arm_length = float(arm_length)
        self.view_radius = float(view_radius)
        self._figure, self._pyplot_window = self._make_figure()
        self._make_artists()

    def _make_figure(self) -> tuple[Figure, bool]:
        """Return the figure and whether it is shown in a pyplot window."""
        figsize = (self.width / _DPI, self.height / _DPI)
        if self.mode == "human":
            import matplotlib.pyplot as plt  # only "human" touches pyplot's global state

            figure = plt.figure(figsize=figsize, dpi=_DPI)
            if figure.canvas.required_interactive_framework is not None:
                figure.show()
                return figure, True
            plt.close(figure)
            warnings.warn(
                f"render_mode='human' needs an interactive matplotlib backend, but the backend is "
                f"{plt.get_backend()!r} (no display?); drawing off-screen instead.",
                RuntimeWarning,
                stacklevel=3,
            )
        figure = Figure(figsize=figsize, dpi=_DPI)
        FigureCanvasAgg(figure)
        return figure, False

    def _make_artists(self) -> None:
        figure = self._figure
        figure.subplots_adjust(left=0.0, right=0.97, bottom=0.04, top=1.04)
        ax = figure.add_subplot(projection="3d")
        ax.view_init(elev=_ELEVATION_DEG, azim=_AZIMUTH_DEG)
        ax.set_box_aspect((1.0, 1.0, 1.0), zoom=_AXES_ZOOM)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("altitude -z [m]")
        self._ax = ax
        nothing = ([], [], [])
        self._trail_line = ax.plot(*nothing, color="tab:gray", lw=1.0, alpha=0.7)[0]
        self._reference_marker = ax.plot(*nothing, marker="x", color="tab:green", ms=10, mew=2.5, ls="")[0]
        self._rod_line = ax.plot(*nothing, color="saddlebrown", lw=1.5)[0]
        self._arm_lines = ax.plot(*nothing, color="black", lw=3.0)[0]
        # Front rotors (positive body-i side) red, rear rotors blue, so heading is visible.
        self._front_rotor_lines = ax.plot(*nothing, color="tab:red", lw=2.0)[0]
        self._rear_rotor_lines = ax.plot(*nothing, color="tab:blue", lw=2.0)[0]
        # Shadow of the UAV, rod and payload on the floor of the view: a depth cue.
        self._shadow_line = ax.plot(*nothing, color="black", alpha=0.25, lw=1.5, marker="o", ms=4)[0]
        self._payload_marker = ax.plot(*nothing, marker="o", color="tab:orange", mec="black", ms=11, ls="")[0]
        self._wind_quiver = None
        self._wind_label = ax.text(0.0, 0.0, 0.0, "", color="teal", fontsize=9, ha="center")
        self._title = figure.text(0.01, 0.99, "", va="top", ha="left", fontsize=9, family="monospace")

        # Rotor circles in body (i, j) coordinates, relative to each rotor centre.
        angles = np.linspace(0.0, 2.0 * math.pi, _ROTOR_CIRCLE_POINTS)
        radius = _ROTOR_RADIUS_FRACTION * self.arm_length
        self._circle_ij = radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)
        diagonal = self.arm_length / math.sqrt(2.0)
        # Rotor centres along the body i +- j diagonals, (body i, body j) coordinates.
        self._front_rotors_ij = diagonal * np.array([[1.0, 1.0], [1.0, -1.0]])
        self._rear_rotors_ij = diagonal * np.array([[-1.0, -1.0], [-1.0, 1.0]])

    def draw(
        self,
        state: npt.ArrayLike,
        rod_length: float,
        reference_position: npt.ArrayLike,
        wind_velocity: npt.ArrayLike,
        time: float,
        trail: npt.ArrayLike | None = None,
        info_text: str | None = None,
    ) -> np.ndarray | None:
        """Draw one frame.

        Args:
            state: finite state vector (q, q_dot), shape (16,); only q is drawn.
            rod_length: rod length l from the UAV centre to the payload [m].
            reference_position: inertial reference position, shape (3,) [m]; hidden when outside
                the view.
            wind_velocity: inertial wind velocity, shape (3,) [m/s].
            time: simulation time [s].
            trail: past inertial UAV positions, shape (n, 3) [m], oldest first; points outside the
                view are hidden.
            info_text: extra lines printed under the time.

        Returns:
            The frame as a (height, width, 3) uint8 array for ``"rgb_array"``, None for
            ``"human"``.

        Raises:
            RuntimeError: after ``close``.
            ValueError: for wrong shapes or a non-finite state.
        """
        if self._figure is None:
            raise RuntimeError("Renderer.draw called after close()")
        state = np.asarray(state, dtype=float)
        if state.shape != (N_STATE,):
            raise ValueError(f"state must have shape ({N_STATE},), got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError(f"state must be finite to be drawn, got {state}")
        reference = _vector3(reference_position, "reference_position")
        wind = _vector3(wind_velocity, "wind_velocity")

        position = state[POS]
        R = rotation_matrix(*state[ATT])  # rows: body axes in inertial components (Eq. 1)
        alpha, beta = state[ALPHA], state[BETA]
        ca = math.cos(alpha)
        payload = position + rod_length * np.array(
            [ca * math.sin(beta), -math.sin(alpha), ca * math.cos(beta)]
        )  # Eq. 3

        centre = _to_plot(position + np.array([0.0, 0.0, 0.5 * rod_length]))
        self._set_view(centre)
        uav = _to_plot(position)
        body_ij = _to_plot(R[:2])  # body i and j axes in plot coordinates, shape (2, 3)

        arms = np.concatenate([self._front_rotors_ij, -self._front_rotors_ij]) @ body_ij
        arm_points = np.full((6, 3), np.nan)  # two segments through the centre, NaN-separated
        arm_points[[0, 3]] = uav + arms[:2]
        arm_points[[1, 4]] = uav + arms[2:]
        _set_line(self._arm_lines, arm_points)
        _set_line(self._front_rotor_lines, self._rotor_circles(uav, self._front_rotors_ij, body_ij))
        _set_line(self._rear_rotor_lines, self._rotor_circles(uav, self._rear_rotors_ij, body_ij))
        _set_line(self._rod_line, np.stack([uav, _to_plot(payload)]))
        _set_line(self._payload_marker, _to_plot(payload)[None])
        shadow = np.stack([uav, _to_plot(payload)])
        shadow[:, 2] = centre[2] - self.view_radius
        _set_line(self._shadow_line, shadow)
        _set_line(self._reference_marker, self._clip_to_view(_to_plot(reference)[None], centre))
        if trail is None:
            _set_line(self._trail_line, np.empty((0, 3)))
        else:
            trail = np.asarray(trail, dtype=float).reshape(-1, 3)
            _set_line(self._trail_line, self._clip_to_view(_to_plot(trail), centre))
        self._draw_wind(wind, centre)

        distance = float(np.linalg.norm(position - reference))
        lines = [f"t = {time:.2f} s   |UAV - reference| = {distance:.2f} m"]
        if info_text:
            lines.append(info_text)
        self._title.set_text("\n".join(lines))

        canvas = self._figure.canvas
        if self._pyplot_window:
            canvas.draw_idle()
            canvas.flush_events()
            return None
        canvas.draw()
        if self.mode == "human":
            return None
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Release the figure; safe to call more than once."""
        if self._figure is None:
            return
        if self._pyplot_window:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure.clear()
        self._figure = None
        self._wind_quiver = None

    def _set_view(self, centre: np.ndarray) -> None:
        r = self.view_radius
        self._ax.set_xlim(centre[0] - r, centre[0] + r)
        self._ax.set_ylim(centre[1] + r, centre[1] - r)  # reversed: see the module docstring
        self._ax.set_zlim(centre[2] - r, centre[2] + r)

    def _clip_to_view(self, points: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """Replace plot-coordinate points outside the view cube by NaN (matplotlib skips them)."""
        outside = np.any(np.abs(points - centre) > self.view_radius, axis=1)
        return np.where(outside[:, None], np.nan, points)

    def _rotor_circles(self, uav: np.ndarray, rotors_ij: np.ndarray, body_ij: np.ndarray) -> np.ndarray:
        """NaN-separated rotor circles in the body (i, j) plane, plot coordinates, shape (n, 3)."""
        circles = (rotors_ij[:, None, :] + self._circle_ij[None]) @ body_ij + uav
        gaps = np.full((len(rotors_ij), 1, 3), np.nan)
        return np.concatenate([circles, gaps], axis=1).reshape(-1, 3)

    def _draw_wind(self, wind: np.ndarray, centre: np.ndarray) -> None:
        """Wind arrow centred above the view centre, length proportional to speed (clipped)."""
        speed = float(np.linalg.norm(wind))
        length = min(
            _WIND_ARROW_SCALE_FRACTION * self.view_radius * speed,
            _WIND_ARROW_MAX_FRACTION * self.view_radius,
        )
        midpoint = centre + np.array([0.0, 0.0, _WIND_ANCHOR_ALTITUDE_FRACTION * self.view_radius])
        arrow = _to_plot(wind) * (length / speed) if speed > 0.0 else np.zeros(3)
        tail = midpoint - 0.5 * arrow
        if self._wind_quiver is not None:
            self._wind_quiver.remove()
        # A 3-D quiver cannot update its vectors in place; replacing it costs about a millisecond.
        self._wind_quiver = self._ax.quiver(*tail, *arrow, color="tab:cyan", lw=2.0, arrow_length_ratio=0.25)
        self._wind_label.set_position_3d(midpoint + np.array([0.0, 0.0, 0.1 * self.view_radius]))
        self._wind_label.set_text(f" wind {speed:.1f} m/s")


def _vector3(value: npt.ArrayLike, name: str) -> np.ndarray:
    vector = np.asarray(value, dtype=float)
    if vector.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {vector.shape}")
    return vector


def _set_line(line, points: np.ndarray) -> None:
    """Set the data of a 3-D line from plot-coordinate points, shape (n, 3)."""
    line.set_data_3d(points[:, 0], points[:, 1], points[:, 2])
