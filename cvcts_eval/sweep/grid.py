"""Grid files: reading one (a path or a shipped grid's name), validating it into a :class:`Grid`,
and counting its points from its lists' lengths before any is made (:data:`MAX_POINTS`).

The format is the package's docstring (:mod:`cvcts_eval.sweep`). Nothing here expands points or
reads a scene: that is :mod:`cvcts_eval.sweep.plan`.
"""

from __future__ import annotations

import importlib.resources
import itertools
import math
import os
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import files
from ..config import describe
from ..errors import ConfigError, did_you_mean
from ..methods import method_names, method_section

__all__ = ["Grid", "Preset", "Product", "THESIS_PROTOCOL", "QUICK_PROTOCOL", "PROTOCOLS",
           "THESIS_EXPERIMENTS", "MAX_POINTS", "EXECUTORS", "IMAGE_CHOICES", "shipped_grids", "load_grid", "parse_grid",
           "check_point_count",
           "toml_value", "override_text"]

#: Thesis section 4: 110 frames, the first 10 dropped, three repetitions averaged.
THESIS_PROTOCOL = ("timing.frames=100", "timing.warmup=10", "timing.repeats=3")
#: For CI and software renderers: the machinery, not the figures.
QUICK_PROTOCOL = ("timing.frames=2", "timing.warmup=1", "timing.repeats=1")
PROTOCOLS = {"thesis": THESIS_PROTOCOL, "quick": QUICK_PROTOCOL, "scene": ()}
#: The thesis's experiments a grid may reproduce (``reference/thesis_tables.csv``).
THESIS_EXPERIMENTS = ("cascade_count", "cascade_size", "cascade_resolution", "vertices",
                      "defaults", "texture_size")
#: The most points one sweep may have: every scene's points together, counted from the lengths
#: of the grid's lists before any point is made (each point is at least a frame, an Embree trace
#: and a validation of tens of milliseconds; 10,000 is days of GPU time by the thesis's protocol).
MAX_POINTS = 10_000
#: Where points run (``--executor``) and which points leave gallery images (``--images``).
EXECUTORS = ("local", "dask")
IMAGE_CHOICES = ("first", "all", "none")

_GRID_KEYS = ("name", "description", "thesis_experiment", "protocol", "methods", "fixed",
              "presets")
_SEGMENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*|[0-9]+")


@dataclass(frozen=True)
class Preset:
    """One named point: ``settings`` are ``(dotted path, value)`` pairs."""

    name: str
    method: str
    settings: tuple[tuple[str, Any], ...]
    #: path -> the key as the grid file wrote it (for messages)
    written: tuple[tuple[str, str], ...] = ()


@dataclass(frozen=True)
class Product:
    """One method table: the cartesian product of ``axes`` (``(path, values)`` pairs)."""

    method: str
    label: str     # the method's name, or NAME[1] for its second [[NAME]] table, for messages
    axes: tuple[tuple[str, tuple[Any, ...]], ...]
    written: tuple[tuple[str, str], ...] = ()

    @property
    def count(self) -> int:
        """The number of points: the product of the lists' lengths (1 for an empty table)."""
        return math.prod(len(values) for _, values in self.axes)

    def combinations(self) -> list[tuple[tuple[str, Any], ...]]:
        paths = [p for p, _ in self.axes]
        return [tuple(zip(paths, combo))
                for combo in itertools.product(*[values for _, values in self.axes])]


@dataclass(frozen=True)
class Grid:
    """A validated grid file."""

    name: str
    source: str               # the file, or "experiments/NAME.toml" for a shipped grid
    text: str                 # the file as read (copied to DIR/grid.toml)
    methods: tuple[str, ...]
    products: tuple[Product, ...]
    presets: tuple[Preset, ...] = ()
    fixed: tuple[tuple[str, Any], ...] = ()
    protocol: str = "thesis"
    description: str = ""
    thesis_experiment: str | None = None

    def point_count(self) -> int:
        """Points a scene (before equal points are merged), from the lists' lengths alone."""
        return sum(prod.count for prod in self.products) + len(self.presets)

    def swept_paths(self, method: str) -> set[str]:
        """Every dotted key a point of ``method`` sets itself."""
        out = {p for prod in self.products if prod.method == method for p, _ in prod.axes}
        return out | {p for pre in self.presets if pre.method == method for p, _ in pre.settings}

    def file_text(self) -> str:
        """What the sweep folder's ``grid.toml`` gets: the file as read, or for a grid given as
        an object, a comment and its name."""
        return self.text or (f"# grid {self.name!r} was given as an object, not a file\n"
                             f"name = {toml_value(self.name)}\n")


# --------------------------------------------------------------------------------------------
# reading


def shipped_grids() -> list[str]:
    """Names of the grids shipped in ``cvcts_eval/experiments/`` (usable as ``--grid NAME``)."""
    folder = importlib.resources.files("cvcts_eval") / "experiments"
    try:
        return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def _read_grid(grid: str | os.PathLike) -> tuple[str, str]:
    """(source label, text) of a grid file path or shipped grid name. A path that exists must be
    a regular file (a link to one is followed) of at most ``files.LIMITS["grid"]`` bytes: a FIFO,
    a device, a directory or a huge file is one line, checked before a byte is read."""
    text_arg = os.fspath(grid)
    if not text_arg.strip() or "\0" in text_arg:
        raise ConfigError("--grid", "-", "is empty or holds a NUL byte: name a grid file or a "
                                         "shipped grid")
    path = Path(text_arg)
    if os.path.lexists(path):
        data = files.read_bytes(path, limit=files.LIMITS["grid"], what="grid file (.toml)")
        try:
            return str(path), data.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise ConfigError(path, "-", f"is not UTF-8 text (byte {exc.start})") from None
    if re.fullmatch(r"[A-Za-z0-9_.-]+", text_arg) and not text_arg.endswith(".toml"):
        resource = importlib.resources.files("cvcts_eval") / "experiments" / f"{text_arg}.toml"
        if resource.is_file():
            return f"experiments/{text_arg}.toml", resource.read_text(encoding="utf-8")
    known = ", ".join(shipped_grids()) or "none"
    raise ConfigError("--grid", text_arg, f"no such grid file or shipped grid (shipped: {known})")


def load_grid(grid: str | os.PathLike) -> Grid:
    """Read and validate a grid file, or a shipped grid by name (``thesis-count``)."""
    source, text = _read_grid(grid)
    try:
        data = tomllib.loads(text)
        return parse_grid(data, source, text=text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "-", f"invalid TOML: {exc}") from None
    except RecursionError:   # arrays nested hundreds deep
        raise ConfigError(source, "-", "nests arrays or tables too deeply") from None


def check_point_count(grid: Grid, scenes: int) -> int:
    """The points of ``grid`` on ``scenes`` scenes, counted from its lists' lengths; more than
    :data:`MAX_POINTS` is one :class:`ConfigError` naming the count."""
    each = grid.point_count()
    total = each * scenes
    if total > MAX_POINTS:
        if scenes == 1:
            raise ConfigError(grid.source, "-", f"has {each:,} points: over the limit of "
                                                f"{MAX_POINTS:,} points a sweep; split the grid")
        raise ConfigError("sweep", "SCENE", f"{scenes:,} scenes x {each:,} points of grid "
                          f"{grid.name!r} make {total:,} points: over the limit of "
                          f"{MAX_POINTS:,} points a sweep; split the scenes or the grid")
    return total



# --------------------------------------------------------------------------------------------
# validating


def _check_value(source: str, key: str, value: Any, *, what: str = "value") -> None:
    """A setting value: a TOML scalar or a (nested) list of them; tables and dates are not."""
    if isinstance(value, dict):
        raise ConfigError(source, key, f"a table is not a setting {what} (quote dotted keys: "
                                       f"\"render.width\" = ...)")
    if isinstance(value, list):
        for item in value:
            _check_value(source, key, item, what=what)
    elif not isinstance(value, (bool, int, float, str)):
        raise ConfigError(source, key, f"{type(value).__name__} is not a setting {what}")


def _flatten(table: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """Nested tables (unquoted dotted keys) to ``(dotted key, leaf)`` pairs, in file order."""
    out = []
    for key, value in table.items():
        if isinstance(value, dict) and value:
            out += _flatten(value, f"{prefix}{key}.")
        else:
            out.append((f"{prefix}{key}", value))
    return out


def _check_path(source: str, key: str, path: str) -> None:
    parts = path.split(".")
    if len(parts) < 2 or not all(_SEGMENT.fullmatch(p) for p in parts) or parts[0].isdecimal():
        raise ConfigError(source, key, f"{path!r} is not a section.key path")


def _setting_paths(source: str, table_label: str, table: Mapping[str, Any], section: str | None,
                   foreign: Mapping[str, str]) -> list[tuple[str, str, Any]]:
    """``(path, written key, value)`` of a method table, preset or [fixed].

    A bare key is a key of ``section`` (the method's); a dotted key is a whole path. ``foreign``
    maps the other methods' sections to their names: their keys cannot change these points.
    """
    out, seen = [], {}
    for written, value in _flatten(table):
        key = f"{table_label}.{written}"
        if "." not in written:
            if section is None:
                raise ConfigError(source, key, "expected a section.key path (e.g. "
                                               "\"render.width\")")
            path = f"{section}.{written}"
        else:
            path = written
        _check_path(source, key, path)
        head = path.split(".", 1)[0]
        if head in foreign:
            raise ConfigError(source, key, f"is a setting of method {foreign[head]!r}; it cannot "
                                           f"change the points of {table_label.split('[')[0]!r}")
        if path in seen:
            raise ConfigError(source, key, f"sets {path!r} again (also set as {seen[path]!r})")
        seen[path] = written
        out.append((path, written, value))
    return out


def parse_grid(data: Mapping[str, Any], source: str | os.PathLike, *, text: str = "") -> Grid:
    """Validate a parsed grid document (see the package docstring for the format). The parts
    are checked in file-format order: the keys, the header, the method tables, the presets,
    [fixed], the methods list; the points are counted (:data:`MAX_POINTS`) as they are read."""
    source = os.fspath(source)
    registry = method_names()
    sections = {m: method_section(m) for m in registry}
    _check_keys(data, source, registry)
    name, description, experiment, protocol = _header(data, source)
    products, table_methods = _products(data, source, registry, sections)
    presets = _presets(data, source, registry, sections,
                       counted=sum(prod.count for prod in products))
    fixed = _fixed(data, source, products)
    methods = _methods(data, source, registry, products, table_methods, presets)
    _check_total(source, "-", sum(prod.count for prod in products) + len(presets))
    return Grid(name=name, source=source, text=text, methods=methods, products=tuple(products),
                presets=tuple(presets), fixed=tuple(fixed), protocol=protocol,
                description=description, thesis_experiment=experiment)


def _check_keys(data: Mapping[str, Any], source: str, registry: tuple[str, ...]) -> None:
    for key in data:
        if key not in _GRID_KEYS and key not in registry:
            kind = (isinstance(data[key], dict)
                    or (isinstance(data[key], list) and data[key]
                        and all(isinstance(t, dict) for t in data[key])))
            if kind:
                raise ConfigError(source, key, "unknown shadow method; known: "
                                  + ", ".join(registry) + did_you_mean(key, registry))
            raise ConfigError(source, key, "unknown key" + did_you_mean(key, (*_GRID_KEYS,
                                                                                *registry)))


def _header(data: Mapping[str, Any], source: str) -> tuple[str, str, str | None, str]:
    """``(name, description, thesis_experiment, protocol)``, each checked."""
    name = data.get("name")
    if name is None:
        raise ConfigError(source, "name", "missing (required)")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(source, "name", f"expected a non-empty string, got {describe(name)}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(source, "description", f"expected a string, got {describe(description)}")
    experiment = data.get("thesis_experiment")
    if experiment is not None and experiment not in THESIS_EXPERIMENTS:
        raise ConfigError(source, "thesis_experiment",
                          f"must be one of {', '.join(map(repr, THESIS_EXPERIMENTS))}, "
                          f"got {describe(experiment)}")
    protocol = data.get("protocol", "thesis")
    if protocol not in PROTOCOLS:
        raise ConfigError(source, "protocol", f"must be one of {', '.join(map(repr, PROTOCOLS))}, "
                                              f"got {describe(protocol)}")
    return name, description, experiment, protocol


def _products(data: Mapping[str, Any], source: str, registry: tuple[str, ...],
              sections: Mapping[str, str]) -> tuple[list[Product], list[str]]:
    """The method tables (``[NAME]`` or ``[[NAME]]``), and the methods that have one; the points
    are counted from the lists' lengths as they are read, before a value is looked at."""
    products: list[Product] = []
    table_methods: list[str] = []
    total = 0
    for method in [k for k in data if k in registry]:
        raw = data[method]
        tables = raw if isinstance(raw, list) else [raw]
        if not tables or not all(isinstance(t, dict) for t in tables):
            raise ConfigError(source, method, f"expected a table [{method}] or tables "
                                              f"[[{method}]], got {describe(raw)}")
        foreign = {s: m for m, s in sections.items() if m != method}
        table_methods.append(method)
        for index, table in enumerate(tables):
            label = method if len(tables) == 1 else f"{method}[{index}]"
            entries = _setting_paths(source, label, table, sections[method], foreign)
            for path, key, values in entries:
                where = f"{label}.{key}"
                if not isinstance(values, list):
                    raise ConfigError(source, where, f"expected a list of values (one point "
                                      f"each), got {describe(values)}; a single value is "
                                      f"[{toml_value(values) if _is_value(values) else '...'}]")
                if not values:
                    raise ConfigError(source, where, "is an empty list: no points")
            # counted from the lengths alone, before a value is looked at
            count = math.prod(len(values) for _, _, values in entries)
            if total + count > MAX_POINTS:
                lengths = " x ".join(f"{len(values):,}" for _, _, values in entries)
                _check_total(source, label, total + count,
                             f"its {count:,} points ({lengths} values)")
            products.append(_product(source, method, label, entries))
            total += products[-1].count
    return products, table_methods


def _product(source: str, method: str, label: str,
             entries: list[tuple[str, str, Any]]) -> Product:
    """One method table's product, each list's values checked (no value twice)."""
    axes, written = [], []
    for path, key, values in entries:
        where = f"{label}.{key}"
        _check_value(source, where, values)
        seen_values: set = set()
        for v in values:
            same = _same_key(v)
            if same in seen_values:
                raise ConfigError(source, where, f"lists the value {toml_value(v)} twice")
            seen_values.add(same)
        axes.append((path, tuple(values)))
        written.append((path, key))
    return Product(method, label, tuple(axes), tuple(written))


def _presets(data: Mapping[str, Any], source: str, registry: tuple[str, ...],
             sections: Mapping[str, str], *, counted: int) -> list[Preset]:
    """The ``[presets.NAME]`` tables; ``counted``: the method tables' points before them."""
    presets: list[Preset] = []
    raw_presets = data.get("presets", {})
    if not isinstance(raw_presets, dict):
        raise ConfigError(source, "presets", f"expected tables [presets.NAME], got "
                                             f"{describe(raw_presets)}")
    _check_total(source, "presets", counted + len(raw_presets))
    for pname, table in raw_presets.items():
        label = f"presets.{pname}"
        if not isinstance(table, dict):
            raise ConfigError(source, label, f"expected a table [{label}], got {describe(table)}")
        method = table.get("method")
        if method is None:
            raise ConfigError(source, f"{label}.method", "missing (required): the preset's "
                                                         "shadow method")
        if method not in registry:
            raise ConfigError(source, f"{label}.method", f"unknown shadow method "
                              f"{describe(method)}; known: {', '.join(registry)}")
        foreign = {s: m for m, s in sections.items() if m != method}
        rest = {k: v for k, v in table.items() if k != "method"}
        settings, written = [], []
        for path, key, value in _setting_paths(source, label, rest, sections[method], foreign):
            _check_value(source, f"{label}.{key}", value)
            settings.append((path, value))
            written.append((path, key))
        presets.append(Preset(pname, method, tuple(settings), tuple(written)))
    return presets


def _fixed(data: Mapping[str, Any], source: str,
           products: list[Product]) -> list[tuple[str, Any]]:
    """The ``[fixed]`` overrides; a key a method table sweeps cannot also be fixed."""
    raw_fixed = data.get("fixed", {})
    if not isinstance(raw_fixed, dict):
        raise ConfigError(source, "fixed", f"expected a table [fixed], got {describe(raw_fixed)}")
    fixed = []
    for path, key, value in _setting_paths(source, "fixed", raw_fixed, None, {}):
        _check_value(source, f"fixed.{key}", value)
        fixed.append((path, value))
    fixed_paths = {p for p, _ in fixed}
    for prod in products:
        for path, key in prod.written:
            if path in fixed_paths:
                raise ConfigError(source, f"{prod.label}.{key}", f"is both swept here and set "
                                  f"in [fixed] ({path!r}); keep one")
    return fixed


def _methods(data: Mapping[str, Any], source: str, registry: tuple[str, ...],
             products: list[Product], table_methods: list[str],
             presets: list[Preset]) -> tuple[str, ...]:
    """The grid's methods: its ``methods`` list (a listed method without a table or preset gets
    one point at the scene's settings, appended to ``products``), else those with points."""
    present = list(dict.fromkeys(table_methods + [p.method for p in presets]))
    if "methods" in data:
        methods = data["methods"]
        if (not isinstance(methods, list) or not methods
                or not all(isinstance(m, str) for m in methods)):
            raise ConfigError(source, "methods", f"expected a non-empty list of method names, "
                                                 f"got {describe(methods)}")
        for m in methods:
            if m not in registry:
                raise ConfigError(source, "methods", f"unknown shadow method {m!r}; known: "
                                  + ", ".join(registry) + did_you_mean(m, registry))
        if len(set(methods)) != len(methods):
            raise ConfigError(source, "methods", "names a method twice")
        for m in present:
            if m not in methods:
                raise ConfigError(source, "methods", f"does not list {m!r}, which has points in "
                                                     "the grid; add it or remove them")
        for m in methods:
            if m not in present:
                products.append(Product(m, m, ()))
        methods = tuple(methods)
    else:
        methods = tuple(present)
    if not methods:
        raise ConfigError(source, "-", "the grid has no points: add a method table ("
                          + ", ".join(f"[{m}]" for m in registry) + ") or a [presets.NAME]")
    return methods


def _check_total(source: str, key: str, count: int, what: str = "") -> None:
    """Refuse a grid whose points (counted, not made) pass :data:`MAX_POINTS`."""
    if count > MAX_POINTS:
        raise ConfigError(source, key, f"{what + ' make' if what else 'makes'} the grid at "
                          f"least {count:,} points a scene (each method table the product of "
                          f"its lists' lengths, plus the presets): over the limit of "
                          f"{MAX_POINTS:,} points a sweep; split the grid")


def _same_key(value: Any) -> Any:
    """A hashable key equal for values equal as settings (1 and 1.0; not True and 1)."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, (int, float)):
        return ("number", value)
    if isinstance(value, list):
        return ("list", tuple(_same_key(v) for v in value))
    return (type(value).__name__, value)


def _is_value(value: Any) -> bool:
    try:
        toml_value(value)
        return True
    except TypeError:
        return False


# --------------------------------------------------------------------------------------------
# values as --set text


def _toml_string(text: str) -> str:
    out = ['"']
    for ch in text:
        if ch == '"':
            out.append('\\"')
        elif ch == "\\":
            out.append("\\\\")
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    out.append('"')
    return "".join(out)


def toml_value(value: Any) -> str:
    """A setting value as TOML text (what ``--set KEY=TEXT`` parses back to the same value):
    strings quoted, booleans lowercase, lists as ``[a, b]``, floats always with a float form."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"{type(value).__name__} is not a setting value")


def override_text(path: str, value: Any) -> str:
    """``path=value`` as ``--set`` takes it."""
    return f"{path}={toml_value(value)}"
