"""Random streams of one run (docs/model.md §10): one seed, a child stream per component.

The run's seed makes one ``numpy.random.SeedSequence``; every component that draws random
numbers gets its own child of it, at a fixed index listed in :data:`COMPONENTS`. A child
depends only on the seed and its index, so a component added later (a new index) never
changes what the existing ones draw, and neither does the order in which they are used.
"""
from __future__ import annotations

import numpy as np

# component -> its child index, fixed forever: append new components, never renumber.
COMPONENTS = {
    "placement": 0,     # start positions (population.place_evacuees)
    "free_speed": 1,    # free speeds v0 (population.place_evacuees)
    "compliance": 2,    # who follows the signs (signs.SignSystem)
    "count_noise": 3,   # the noise on the counts the signs see (model count_noise, docs/model.md §7)
}


class Streams:
    """The random streams of a run with seed ``seed``: ``streams.rng("placement")``."""

    def __init__(self, seed: int):
        self.seed = int(seed)
        self.root = np.random.SeedSequence(self.seed)

    def sequence(self, component: str, *sub: int) -> np.random.SeedSequence:
        """The component's child sequence (``sub``: a grandchild, e.g. per spawn group);
        the same as ``root.spawn(...)[index]`` (then ``.spawn(...)[sub]``)."""
        if component not in COMPONENTS:
            raise KeyError(f"unknown random stream {component!r}; known: {', '.join(COMPONENTS)} "
                           "(add a new component to evac.model.streams.COMPONENTS)")
        key = self.root.spawn_key + (COMPONENTS[component], *(int(s) for s in sub))
        return np.random.SeedSequence(self.root.entropy, spawn_key=key)

    def rng(self, component: str, *sub: int) -> np.random.Generator:
        """A fresh generator on the component's stream (each call starts it anew)."""
        return np.random.default_rng(self.sequence(component, *sub))


def as_streams(seed_or_streams) -> Streams:
    """A Streams from a seed (int), or the Streams itself."""
    return seed_or_streams if isinstance(seed_or_streams, Streams) else Streams(seed_or_streams)
