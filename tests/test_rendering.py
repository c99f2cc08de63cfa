"""Tests of the matplotlib renderer: image format, that the picture follows the state, lifecycle."""

from __future__ import annotations

import matplotlib
import matplotlib.image as mpimg
import numpy as np
import pytest

from uav_payload_env.rendering import Renderer
from uav_payload_env.state import ALPHA, BETA, N_STATE, PHI, PSI, THETA, Z

ROD_LENGTH = 2.0  # [m], the paper's rod
WIND = np.array([2.0, 1.0, 0.0])  # [m/s], the paper's wind
ORANGE = np.array([255, 127, 14])  # matplotlib "tab:orange", the payload
RED = np.array([214, 39, 40])  # matplotlib "tab:red", the front rotors


def hover_state(**coordinates: float) -> np.ndarray:
    """UAV at 10 m altitude (z = -10, k down), with the given coordinates set."""
    indices = {"phi": PHI, "theta": THETA, "psi": PSI, "alpha": ALPHA, "beta": BETA}
    state = np.zeros(N_STATE)
    state[Z] = -10.0
    for name, value in coordinates.items():
        state[indices[name]] = value
    return state


def draw(renderer: Renderer, state: np.ndarray, **kwargs) -> np.ndarray:
    reference = state[:3] + np.array([1.0, 0.5, 0.0])
    return renderer.draw(state, ROD_LENGTH, reference, WIND, 1.5, **kwargs)


def colour_centroid(frame: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """Mean (row, column) of the pixels within a small distance of an RGB colour.

    The tolerance of 40 (of 255 per channel) admits the antialiased edges of the artist and no
    other artist: every other colour in the scene is more than 80 away from both reference colours.
    """
    mask = np.linalg.norm(frame.astype(float) - colour, axis=-1) < 40.0
    assert mask.sum() > 10, "colour not found in the frame"
    return np.argwhere(mask).mean(axis=0)


@pytest.fixture
def renderer():
    renderer = Renderer("rgb_array")
    yield renderer
    renderer.close()


def test_rgb_array_shape_and_dtype(renderer):
    frame = draw(renderer, hover_state())
    assert frame.shape == (480, 640, 3)
    assert frame.dtype == np.uint8


@pytest.mark.parametrize(("width", "height"), [(321, 199), (100, 100), (1280, 720)])
def test_rgb_array_shape_follows_requested_size(width, height):
    renderer = Renderer("rgb_array", width=width, height=height)
    assert draw(renderer, hover_state()).shape == (height, width, 3)
    renderer.close()


def test_frame_is_not_blank(renderer):
    frame = draw(renderer, hover_state())
    background = frame[0, -1]  # top-right corner: figure background, nothing drawn there
    differs = np.any(frame != background, axis=-1)
    assert differs.mean() > 0.05


@pytest.mark.parametrize(
    "changed",
    [{"phi": 0.4}, {"theta": -0.3}, {"psi": 0.8}, {"alpha": 0.5}, {"beta": 0.5}],
)
def test_frame_changes_with_attitude_and_swing(renderer, changed):
    base = draw(renderer, hover_state())
    moved = draw(renderer, hover_state(**changed))
    assert np.any(base != moved)


def test_same_state_gives_same_frame(renderer):
    state = hover_state(phi=0.2, alpha=0.3)
    np.testing.assert_array_equal(draw(renderer, state), draw(renderer, state))


def test_payload_hangs_below_the_uav_at_rest(renderer):
    frame = draw(renderer, hover_state())
    payload_row, payload_column = colour_centroid(frame, ORANGE)
    rotor_row, rotor_column = colour_centroid(frame, RED)
    # The rod is 2 m on a 640x480 view of an 8 m cube: well over 20 px below, nearly vertical.
    assert payload_row > rotor_row + 20
    assert abs(payload_column - rotor_column) < 20


def test_positive_beta_swings_the_payload_towards_positive_x(renderer):
    # Eq. 3: x_p = x + l cos(alpha) sin(beta). In the default view +x runs left to right.
    left = colour_centroid(draw(renderer, hover_state(beta=-0.6)), ORANGE)
    right = colour_centroid(draw(renderer, hover_state(beta=0.6)), ORANGE)
    assert right[1] > left[1] + 20


def test_trail_is_drawn(renderer):
    state = hover_state()
    trail = state[:3] + np.linspace([-2.0, -1.0, 0.0], [0.0, 0.0, 0.0], 20)
    assert np.any(draw(renderer, state) != draw(renderer, state, trail=trail))


def test_info_text_is_drawn(renderer):
    state = hover_state()
    assert np.any(draw(renderer, state) != draw(renderer, state, info_text="reward 1.0"))


def test_demo_frame_saves_as_png(renderer, tmp_path):
    frame = draw(renderer, hover_state(phi=0.3, theta=-0.2, psi=0.5, alpha=0.4, beta=0.6))
    path = tmp_path / "render_demo.png"
    mpimg.imsave(path, frame)
    assert mpimg.imread(path).shape[:2] == (480, 640)


def test_rgb_array_leaves_pyplot_alone():
    plt = pytest.importorskip("matplotlib.pyplot")
    before = plt.get_fignums()
    renderers = [Renderer("rgb_array", width=160, height=120) for _ in range(3)]
    for renderer in renderers:
        draw(renderer, hover_state())
    assert plt.get_fignums() == before
    for renderer in renderers:
        renderer.close()


def test_invalid_mode_raises_and_lists_modes():
    with pytest.raises(ValueError, match="rgb_array.*human"):
        Renderer("ansi")


@pytest.mark.parametrize("kwargs", [{"width": 0}, {"height": -1}, {"arm_length": 0.0}, {"view_radius": -1.0}])
def test_invalid_sizes_raise(kwargs):
    with pytest.raises(ValueError):
        Renderer("rgb_array", **kwargs)


def test_wrong_state_shape_raises(renderer):
    with pytest.raises(ValueError, match="shape"):
        renderer.draw(np.zeros(8), ROD_LENGTH, np.zeros(3), WIND, 0.0)


def test_non_finite_state_raises(renderer):
    state = hover_state()
    state[PHI] = np.nan
    with pytest.raises(ValueError, match="finite"):
        renderer.draw(state, ROD_LENGTH, np.zeros(3), WIND, 0.0)


def test_close_is_idempotent_and_draw_after_close_raises():
    renderer = Renderer("rgb_array")
    draw(renderer, hover_state())
    renderer.close()
    renderer.close()
    with pytest.raises(RuntimeError, match="close"):
        draw(renderer, hover_state())


def test_human_mode_without_display_falls_back_off_screen():
    if matplotlib.get_backend().lower() != "agg":
        pytest.skip("an interactive backend is available; this test must not open a window")
    with pytest.warns(RuntimeWarning, match="interactive"):
        renderer = Renderer("human", width=160, height=120)
    assert draw(renderer, hover_state()) is None
    renderer.close()
    renderer.close()
