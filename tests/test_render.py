"""Off-screen deposit rendering (warpflow/render.py): a real, non-blank picture or a clear skip."""

import numpy as np
import pytest

from warpflow.dem import parabolic_bowl
from warpflow.render import rendering_available, render_deposit

AVAILABLE, REASON = rendering_available()
needs_rendering = pytest.mark.skipif(not AVAILABLE, reason=f"off-screen rendering impossible here: {REASON}")
WINDOW = (400, 300)


def image(path):
    pil = pytest.importorskip("PIL.Image")
    with pil.open(path) as img:
        return np.asarray(img.convert("RGB"), dtype=np.int64)


def saturated_pixels(rgb):
    """Pixels far from grey left of the colour bar: the draped deposit, not the terrain or text."""
    scene = rgb[:, : int(0.8 * rgb.shape[1])]
    return int(np.count_nonzero(scene.max(axis=2) - scene.min(axis=2) > 80))


def test_rendering_available_answers_with_a_reason():
    ok, reason = rendering_available()
    assert isinstance(ok, bool) and isinstance(reason, str) and reason


@needs_rendering
def test_render_deposit_draws_terrain_and_deposit(tmp_path):
    terrain = parabolic_bowl(41, 31, 5.0, curvature=0.01)
    X, Y = terrain.grid.meshgrid()
    depth = np.maximum(0.0, 2.0 - ((X - 100.0) ** 2 + (Y - 75.0) ** 2) / 800.0)

    with_deposit = render_deposit(tmp_path / "deposit.png", terrain, depth, title="bowl", window_size=WINDOW)
    rgb = image(with_deposit)
    assert rgb.shape == (WINDOW[1], WINDOW[0], 3)
    assert rgb.std() > 10.0
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 200  # shading, colour map, labels

    bare = image(render_deposit(tmp_path / "bare.png", terrain, np.zeros_like(depth), window_size=WINDOW))
    # the deposit shows in colour; below the threshold everything is terrain grey
    assert saturated_pixels(rgb) > 1000
    assert saturated_pixels(bare) < 0.1 * saturated_pixels(rgb)


@needs_rendering
def test_render_deposit_refuses_a_mismatched_depth(tmp_path):
    terrain = parabolic_bowl(11, 9, 1.0)
    with pytest.raises(ValueError, match="terrain grid shape"):
        render_deposit(tmp_path / "x.png", terrain, np.zeros((3, 3)), window_size=WINDOW)
