"""An example strategy module (docs/model.md §11 "Adding a policy"): a whole new policy with a
parameter of its own, in one file. Importing it registers the policy "fixed_route"; then
``--policy fixed_route --set fixed_route.route=0`` runs it, ``./run.sh params`` lists it and
its parameter, run.json records ``strategy_params["fixed_route.route"]``.
tests/test_strategies.py imports it, runs it end to end and unregisters it."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evac.model.registry import param, require
from evac.model.strategies import POLICIES, SignPolicy


@dataclass(frozen=True)
class FixedRouteParams:
    """The example policy's parameters."""

    route: int = param(1, "", "the route every sign shows: 0 (its first) or 1 (its second)")

    def validate(self, where: str, prefix: str) -> None:
        require(where, prefix + "route", self.route in (0, 1), "must be 0 or 1")


@POLICIES.register
class FixedRoute(SignPolicy):
    """Example policy: every sign always shows its route ``fixed_route.route``, whatever it counts."""

    name = "fixed_route"
    uses_threshold = False
    senses = "nothing"
    params = FixedRouteParams()

    def display(self, counts):
        return np.full(len(counts), self.params.route, dtype=int)
