"""Named strategies (docs/model.md §11): one registry per kind of choice a parameter makes.

A registry maps a parameter value (a name such as ``"B"`` or ``"in_arm"``) to the class
that implements it. The parameters are checked against it (an unknown name is refused
before any work, with the known names), and the model takes its class from it::

    @POLICIES.register
    class MyPolicy(SignPolicy):
        name = "my_policy"
        ...

Nothing else needs to change: ``--policy my_policy`` then runs it, ``./run.sh params`` lists it.
"""
from __future__ import annotations


class ParameterError(ValueError):
    """A parameter is impossible or unknown; the message says how to fix it."""


class Registry:
    """Strategies of one kind by name; ``key`` is the parameter that names them."""

    def __init__(self, key: str, what: str):
        self.key, self.what = key, what
        self._items: dict[str, object] = {}

    def register(self, obj):
        """Class decorator: register ``obj`` under ``obj.name`` (a second one by that name is refused)."""
        name = getattr(obj, "name", None)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{self.what} {obj!r}: needs a class attribute 'name' (a non-empty str)")
        old = self._items.get(name)
        if old is not None and old is not obj:
            raise ValueError(f"{self.what} {name!r} is already registered ({old!r})")
        self._items[name] = obj
        return obj

    def unregister(self, name: str) -> None:
        """Remove ``name`` (for tests that register a toy strategy)."""
        self._items.pop(name, None)

    def names(self) -> tuple[str, ...]:
        """Known names, in registration order."""
        return tuple(self._items)

    def __contains__(self, name) -> bool:
        return isinstance(name, str) and name in self._items

    def get(self, name, where: str = "parameters"):
        """The strategy registered as ``name``; ParameterError naming the key, the bad value
        and the known names otherwise."""
        try:
            return self._items[name]
        except (KeyError, TypeError):
            raise ParameterError(f"{where}: '{self.key}' must be one of {', '.join(self.names())}; "
                                 f"got {name!r} (unknown {self.what})") from None
