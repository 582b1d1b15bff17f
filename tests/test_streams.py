"""Random streams (docs/model.md §10): one seed, a child stream per component, and a new
component never changes what the others draw."""
import dataclasses

import numpy as np
import pytest

from conftest import CORRIDOR
from evac.model import streams as S
from evac.model.population import place_evacuees
from evac.model.scene import load_scene


def test_a_component_stream_is_the_seed_sequence_child_at_its_index():
    children = np.random.SeedSequence(11).spawn(len(S.COMPONENTS))
    st = S.Streams(11)
    for name, index in S.COMPONENTS.items():
        assert np.array_equal(st.rng(name).random(5), np.random.default_rng(children[index]).random(5))
    # a grandchild (e.g. per spawn group) is the child's own spawn
    grand = children[S.COMPONENTS["placement"]].spawn(3)[2]
    assert np.array_equal(st.rng("placement", 2).random(4), np.random.default_rng(grand).random(4))


def test_components_do_not_disturb_each_other(monkeypatch):
    """Draws of one stream are the same whatever the others drew before, and adding a
    component (a new index) leaves every existing stream as it was."""
    st = S.Streams(3)
    alone = st.rng("free_speed").random(8)
    st2 = S.Streams(3)
    st2.rng("placement").random(1000)                 # another component draws a lot first
    assert np.array_equal(st2.rng("free_speed").random(8), alone)
    before = {n: S.Streams(3).rng(n).random(4) for n in S.COMPONENTS}
    monkeypatch.setitem(S.COMPONENTS, "a_new_component", max(S.COMPONENTS.values()) + 1)
    after = {n: S.Streams(3).rng(n).random(4) for n in before}
    assert all(np.array_equal(before[n], after[n]) for n in before)
    new = S.Streams(3).rng("a_new_component").random(4)
    assert not any(np.array_equal(new, v) for v in before.values())


def test_unknown_component_is_refused_with_the_known_ones():
    with pytest.raises(KeyError, match="unknown random stream 'plaecment'.*placement, free_speed"):
        S.Streams(1).rng("plaecment")


def test_population_does_not_depend_on_signs_or_free_speed_range():
    """Start positions come from the placement stream alone: the same with or without
    signs and with other free speeds; free speeds scale with their range, draw for draw."""
    scene = load_scene(CORRIDOR)
    xy, v0 = place_evacuees(scene, 5)
    no_signs = dataclasses.replace(scene, signs=())
    xy2, v02 = place_evacuees(no_signs, 5)
    assert np.array_equal(xy, xy2) and np.array_equal(v0, v02)
    m = scene.model
    faster = dataclasses.replace(scene, model=dataclasses.replace(m, v0_min=1.0, v0_max=2.0))
    xy3, v03 = place_evacuees(faster, 5)
    assert np.array_equal(xy, xy3)
    u = (v0 - m.v0_min) / (m.v0_max - m.v0_min)       # the same uniforms, mapped to [1, 2]
    assert np.allclose(v03, 1.0 + u, rtol=0, atol=1e-12)
    xy4, _ = place_evacuees(scene, 6)
    assert not np.array_equal(xy, xy4)
