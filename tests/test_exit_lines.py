"""All exit lines at once agree with each exit's own test (docs/model.md §6)."""

import numpy as np

from evac.model.geometry import ExitLines
from evac.model.scene import load_scene

from conftest import CORRIDOR as SCENE


def test_first_crossed_matches_exit_crossed():
    scene = load_scene(SCENE)
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(-1, 29, 20000), rng.uniform(-4.5, 7.5, 20000)])
    k = ExitLines(scene.exits).first_crossed(xy)
    masks = np.array([e.crossed(xy) for e in scene.exits])            # (E, N)
    want = np.where(masks.any(axis=0), np.argmax(masks, axis=0), -1)
    assert np.array_equal(k, want)
    assert (k >= 0).sum() > 100 and set(k[k >= 0]) == set(range(6))
    # by hand: just beyond exit 1's line (upper left, y = 6.5), inside its span; just inside; beside it
    c = scene.exits[0]
    pts = [(c.x, c.y + 1e-6), (c.x, c.y - 1e-6), (c.x + 0.66, c.y + 0.1)]
    assert list(ExitLines(scene.exits).first_crossed(np.array(pts))) == [0, -1, -1]
