"""A node's parameters: typed declarations (:class:`Param`, :func:`param`), their checks, and the frozen
``Params`` dataclass a node declares them in (:class:`NodeParams`); :class:`ParameterError` names the parameter.

A node's module imports them from ``passive_haptics.graph.node`` (re-exported there) or from here; the
launcher checks every value against them before any process starts (``Node.params_of``).
"""

from __future__ import annotations

import copy
import math
import os
import typing
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from passive_haptics.errors import KeyedError
from passive_haptics.messages import value_text


class ParameterError(KeyedError):
    """A parameter value that does not match its declaration; ``key`` is the parameter's name."""

    def __str__(self) -> str:
        return f"parameter '{self.key}': {self.reason}" if self.key else self.reason

    @classmethod
    def of(cls, exc: KeyedError, names: dict[str, str] | None = None, default: str | None = None) -> "ParameterError":
        """A library error as the error of the parameter it came from.

        The outermost name of the library's key is the parameter (``walls`` of
        ``walls[1].radius_m``), renamed through ``names`` (a library argument
        ``links`` is the parameter ``link_lengths_m``); a key that is no
        parameter of its own is ``default``'s. The reason keeps the nested key.
        """
        names = names or {}
        top = exc.top_key
        name = names.get(top, top if default is None else default) or default or top
        whole = exc.key == top and (top in names or top == name)  # the key says nothing the name does not
        return cls(name, exc.reason if whole else str(exc))


@dataclass(frozen=True)
class Param:
    """A typed parameter with a default and a unit.

    ``kind``: float, int, bool, str, or list (of floats, ``length`` fixed or None).
    """

    kind: type
    default: Any
    unit: str = ""
    doc: str = ""
    choices: tuple | None = None
    length: int | None = None
    minimum: float | None = None
    maximum: float | None = None
    item_kind: type = float
    path: bool = False  # a file the node reads: a relative path is resolved (resolve_paths)

    def describe(self) -> str:
        text = value_text(self.kind, self.item_kind)
        if self.kind is list and self.length is not None:
            text += f" of length {self.length}"
        if self.choices:
            text += " (one of " + ", ".join(map(repr, self.choices)) + ")"
        if self.minimum is not None:
            text += f" ≥ {self.minimum}"
        if self.maximum is not None:
            text += f" ≤ {self.maximum}"
        if self.unit:
            text += f" [{self.unit}]"
        return text

    def coerce(self, value: Any) -> Any:
        """The value as this parameter's type, or ParameterError saying what was expected."""
        kind = self.kind
        bad = ParameterError("", f"expected {self.describe()}, got {value!r:.80}")
        if kind is float:
            try:
                finite = type(value) in (int, float) and math.isfinite(value)
            except OverflowError:  # an int beyond float range (10**400): no float at all
                finite = False
            if not finite:
                raise bad
            value = float(value)
        elif kind is int:
            if type(value) is not int:
                raise bad
        elif kind is bool:
            if type(value) is not bool:
                raise bad
        elif kind is str:
            if type(value) is not str:
                raise bad
        elif kind is dict:
            if type(value) is not dict:
                raise bad
        elif kind is list:
            if type(value) not in (list, tuple) or (self.length is not None and len(value) != self.length):
                raise bad
            if self.item_kind is float:
                try:
                    finite = all(type(x) in (int, float) and math.isfinite(x) for x in value)
                except OverflowError:  # an int beyond float range
                    finite = False
                if not finite:
                    raise bad
                value = [float(x) for x in value]
            elif self.item_kind is not object and not all(type(x) is self.item_kind for x in value):
                raise bad  # object: the node checks the items itself
        if self.choices is not None and value not in self.choices:
            raise bad
        for x in value if kind is list and self.item_kind is not object else ([value] if kind in (int, float) else []):
            if (self.minimum is not None and x < self.minimum) or (self.maximum is not None and x > self.maximum):
                raise bad
        return value


_DECL = "node_param"  # field metadata: the Param of a field


def param(default: Any, *, unit: str = "", doc: str = "", choices: tuple | None = None, length: int | None = None,
          minimum: float | None = None, maximum: float | None = None, path: bool = False) -> Any:
    """One parameter of a node, a field of its ``Params`` class (a :class:`NodeParams`)::

        stiffness_N_m: float = param(2000.0, unit="N/m", doc="wall stiffness k", minimum=0.0)

    The field's annotation is the kind: ``float``, ``int``, ``bool``, ``str``, ``dict`` (a table),
    ``list[float]`` (``list[str]``, ``list[dict]``, ...; a bare ``list`` takes any items, which the
    node checks itself). ``length`` fixes a list's length. ``path``: a str naming a file the node reads, which
    :func:`resolve_paths` resolves (relative to the launch file that sets it).
    """
    spec = {"default": default, "unit": unit, "doc": doc, "choices": choices, "length": length,
            "minimum": minimum, "maximum": maximum, "path": path}
    if isinstance(default, (list, dict)):  # a fresh copy per instance, as dataclasses want
        return field(default_factory=lambda: copy.deepcopy(default), metadata={_DECL: spec})
    return field(default=default, metadata={_DECL: spec})


def resolve_paths(decls: dict[str, Param], values: dict, base_dir: str, base_dirs: dict[str, str] | None = None) -> dict:
    """``values`` with each file parameter (``param(..., path=True)``) that is a relative path made absolute:
    joined to ``base_dirs[name]``, else ``base_dir`` (the directory of the launch file that sets it: the launch
    check passes them); ``~`` expanded; '' (no file), absolute paths and other parameters as they are. The one
    resolution of a file parameter: the launch check and the node both take their values through it
    (``Node.params_of``), and the launcher hands the node the resolved value, so both read the same file."""
    out = dict(values)
    for name, value in values.items():
        decl = decls.get(name)
        if decl is not None and decl.path and isinstance(value, str) and value:
            path = os.path.expanduser(value)
            out[name] = path if os.path.isabs(path) else os.path.normpath(
                os.path.join((base_dirs or {}).get(name, base_dir), path))
    return out


def launch_cwd() -> str:
    """Where ``phd launch`` was run (a node runs in its run directory; the launcher tells it): what a file parameter
    given to a node outside any launch file is relative to."""
    return os.environ.get("PHD_LAUNCH_CWD") or os.getcwd()


def _kind_of(hint: Any, where: str) -> tuple[type, type]:
    """(kind, item_kind) of Param from a field's annotation."""
    origin, args = typing.get_origin(hint) or hint, typing.get_args(hint)
    if origin in (float, int, bool, str, dict):
        return origin, float
    if origin is list:
        item = args[0] if args else object
        item = object if item is Any else typing.get_origin(item) or item
        if item in (float, int, bool, str, list, dict, object):
            return list, item
    raise TypeError(f"{where}: a parameter is a float, int, bool, str, dict or list[...], not {hint!r}")


@typing.dataclass_transform(kw_only_default=True, frozen_default=True, field_specifiers=(param,))
class NodeParams:
    """A node's validated parameters: a frozen dataclass with one field per parameter.

    A node declares them as a subclass named ``Params`` whose fields are made with :func:`param`;
    subclassing makes it a frozen, keyword-only dataclass (no decorator needed) and derives the
    name -> :class:`Param` table, ``Node.parameters``, from it. ``self.params`` of a node is an
    instance, built by ``Node.params_of`` from checked values.
    """

    __parameters__: ClassVar[dict[str, Param]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        dataclass(frozen=True, kw_only=True)(cls)
        hints = None
        table = {}
        for f in fields(cls):
            decl = f.metadata.get(_DECL)
            if decl is None:
                raise TypeError(f"{cls.__qualname__}.{f.name}: declare a parameter with param(...)")
            if not isinstance(decl, Param):
                hints = hints if hints is not None else typing.get_type_hints(cls)
                kind, item_kind = _kind_of(hints[f.name], f"{cls.__qualname__}.{f.name}")
                decl = Param(kind, item_kind=item_kind, **decl)
            table[f.name] = decl
        cls.__parameters__ = table

    def as_dict(self) -> dict:
        """The values by name, in declaration order (what graph.json and a node's config hold)."""
        return {name: getattr(self, name) for name in self.__parameters__}


def _params_class(name: str, table: dict[str, Param]) -> type[NodeParams]:
    """The Params class of a node that declares its parameters the old way, as a name -> Param table."""
    namespace: dict[str, Any] = {"__annotations__": {n: Any for n in table}, "__qualname__": name}
    for n, decl in table.items():
        namespace[n] = field(default_factory=lambda d=decl.default: copy.deepcopy(d), metadata={_DECL: decl})
    return type(name, (NodeParams,), namespace)
