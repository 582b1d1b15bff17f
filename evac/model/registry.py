"""Named strategies (docs/model.md §11): one registry per kind of choice a parameter makes.

A registry maps a parameter value (a name such as ``"B"`` or ``"in_arm"``) to the class
that implements it. The parameters are checked against it (an unknown name is refused
before any work, with the known names), and the model takes its class from it::

    @POLICIES.register
    class MyPolicy(SignPolicy):
        name = "my_policy"
        ...

Nothing else needs to change: ``--policy my_policy`` then runs it, ``./run.sh params`` lists it.

A strategy with parameters of its own gives them as a class attribute ``params``: an
instance (the defaults) of a frozen dataclass whose fields are made by :func:`param`
(default, unit, help; ``old``: a flat ModelParams name it was known by before). They are
set as ``NAME.FIELD`` (``--set C.margin=4``, ``C.margin = 4`` in a scene's ``[model]``)
and checked with the other parameters (evac/model/params.py, docs/model.md §11).
A compiled path is taken only for what a class declares in its own body (:func:`declared`),
never for what it inherits.
"""
from __future__ import annotations

import dataclasses


class ParameterError(ValueError):
    """A parameter is impossible or unknown; the message says how to fix it."""


def param(default, unit: str, help: str, choices=None, old: str | None = None):
    """A strategy parameter's field (the format of evac/model/params.py ``param``): default,
    unit ("1" dimensionless, "" none), meaning; ``choices`` the tuple of names its value must
    be in; ``old`` the flat ModelParams name it had before (still accepted, and written to
    run.json's ``model``)."""
    meta = {"unit": unit, "help": help}
    if choices is not None:
        meta["choices"] = tuple(choices)
    if old is not None:
        meta["old"] = old
    return dataclasses.field(default=default, metadata=meta)


def require(where: str, key: str, ok: bool, why: str) -> None:
    """ParameterError ``where: 'key' why`` unless ``ok`` (a params dataclass's ``validate``)."""
    if not ok:
        raise ParameterError(f"{where}: '{key}' {why}")


def declared(obj, attr: str, default=None):
    """``attr`` as the class of ``obj`` (or ``obj``, a class) declares it in its own body,
    ``default`` if it does not: what a subclass inherits is not declared (§11: a subclass of
    the adaptive sign that overrides ``display`` does not inherit its compiled kernel)."""
    cls = obj if isinstance(obj, type) else type(obj)
    return cls.__dict__.get(attr, default)


REGISTRIES: list["Registry"] = []   # every registry, in the order made (strategy parameters)


class Registry:
    """Strategies of one kind by name; ``key`` is the parameter that names them."""

    def __init__(self, key: str, what: str):
        self.key, self.what = key, what
        self._items: dict[str, object] = {}
        REGISTRIES.append(self)

    def register(self, obj):
        """Class decorator: register ``obj`` under ``obj.name`` (a second one by that name is
        refused, and so is a second strategy with parameters by that name in any registry:
        ``NAME.FIELD`` must say whose)."""
        name = getattr(obj, "name", None)
        if not isinstance(name, str) or not name:
            raise TypeError(f"{self.what} {obj!r}: needs a class attribute 'name' (a non-empty str)")
        old = self._items.get(name)
        if old is not None and old is not obj:
            raise ValueError(f"{self.what} {name!r} is already registered ({old!r})")
        p = getattr(obj, "params", None)
        if p is not None:
            if "." in name or not (dataclasses.is_dataclass(p) and not isinstance(p, type)
                                   and p.__dataclass_params__.frozen):
                raise TypeError(f"{self.what} {name!r}: 'params' must be an instance of a frozen dataclass "
                                f"(its defaults) and the name free of '.'")
            other = [c for c in Registry.with_params(name) if c is not obj]
            if other:
                raise ValueError(f"{self.what} {name!r}: another strategy with parameters has that name "
                                 f"({other[0]!r}); NAME.FIELD would be ambiguous")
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

    @staticmethod
    def with_params(name: str) -> list:
        """The registered strategies named ``name`` (any registry) that have parameters (at most one)."""
        return [r._items[name] for r in REGISTRIES
                if name in r._items and getattr(r._items[name], "params", None) is not None]

    @staticmethod
    def all_with_params() -> list[tuple["Registry", str, object]]:
        """(registry, name, class) of every registered strategy with parameters, in registry order."""
        return [(r, n, c) for r in REGISTRIES for n, c in r._items.items()
                if getattr(c, "params", None) is not None]
