"""World.run steps with O.step() (docs/yade_notes.md "The step's Python side"):
it stops after the step whose hook returns False, re-raises the hook's exception, runs
Ctrl-C's handler between steps, and the bulk read equals each body's own state."""
import os
import signal

import numpy as np
import pytest

from evac.engine import yade_bridge
from evac.model.params import ModelParams

pytestmark = pytest.mark.yade


def _world(n=6):
    xy = np.column_stack((np.arange(n) * 1.0 + 1.0, np.full(n, 1.0)))
    walls = []
    return yade_bridge.World(ModelParams(), 0.01, walls, xy)


def test_run_stops_after_the_step_whose_hook_says_false_and_on_chunk_runs():
    w = _world()
    seen, chunks = [], []

    def hook(world):
        seen.append(world.iteration)
        world.apply_forces(np.tile([50.0, 0.0], (int(world.alive.sum()), 1)))
        return world.iteration < 13

    steps = w.run(hook, 1000, chunk=5, on_chunk=lambda world: chunks.append(world.iteration))
    assert steps == 14 and w.iteration == 14 and seen == list(range(14))
    assert chunks == [5, 10, 14]
    assert w.run(lambda world: None, 7) == 7 and w.iteration == 21   # max_steps


def test_hook_exception_is_raised_after_its_step():
    w = _world()

    def hook(world):
        if world.iteration == 3:
            raise ValueError("boom")

    with pytest.raises(ValueError, match="boom"):
        w.run(hook, 100)
    assert w.iteration == 4


def test_ctrl_c_in_the_hook_raises_keyboard_interrupt_after_the_step_and_restores_the_handler():
    w = _world()
    before = signal.getsignal(signal.SIGINT)
    caught = []

    def hook(world):
        try:
            if world.iteration == 2:
                os.kill(os.getpid(), signal.SIGINT)   # Ctrl-C while YADE steps
            for _ in range(1000):                     # Python code: a raising handler would fire here
                pass
        except KeyboardInterrupt:                     # never inside the step
            caught.append(world.iteration)
            raise

    with pytest.raises(KeyboardInterrupt):
        w.run(hook, 100)
    assert caught == [] and w.iteration == 3
    assert signal.getsignal(signal.SIGINT) is before


def test_bulk_read_equals_each_state_and_pyrunner_skips_globals_update():
    w = _world()
    w.run(lambda world: world.apply_forces(np.tile([30.0, 10.0], (6, 1))) and None, 20)
    xy, _ = w.peek_state()
    for i in range(6):
        pos, _ = w.body_state(i)
        assert np.array_equal(xy[i], pos)
    w.remove(np.array([1, 4]))
    xy, vel = w.read_state()
    assert xy.shape == (4, 2) and np.array_equal(xy[2], w.body_state(3)[0])
    runner = [e for e in w.O.engines if e.label == "evac_behaviour"][0]
    assert runner.updateGlobals is False
    # the cached id list follows removals: forces go to the alive bodies only
    w.apply_forces(np.array([[1.0, 0.5], [2.0, 0.5], [3.0, 0.5], [4.0, 0.5]]))   # evacuees 0, 2, 3, 5
    assert [w.contact_forces(i)[0] for i in (0, 2, 3, 5)] == [1.0, 2.0, 3.0, 4.0]
