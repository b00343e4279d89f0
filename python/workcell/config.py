"""One strict reader for every YAML file the Python side reads (launch files, planning problems,
camera and executor configurations, grasp templates, skill files), the twin of
`core/include/workcell/core/config.hpp`.

The rules: a field that is read and missing, of the wrong kind, not finite or out of range; a
repeated key; and a field present but never read (a misspelt key would otherwise keep its default
without a word), each raise ConfigError with the message `file:line: field 'a.b': what`.

    root = config.load(path)            # or config.from_text(text, name)
    rate = root.number("rate_hz", 30.0)
    box = root.section("workspace")
    ...
    root.finish()                       # refuses the fields never asked for, in every section read
"""
from __future__ import annotations

import math
import pathlib

import yaml


class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names file, line and field."""


class _Mapping(dict):
    """A YAML mapping that remembers its line and the line of each key (1-based)."""
    line = 0
    key_lines: dict = {}


class _Sequence(list):
    line = 0


class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """SafeLoader (libyaml's parser where PyYAML has it: five times faster on a template library's
    clouds) that keeps line numbers and refuses repeated keys."""


def _construct_mapping(loader, node):
    mapping = _Mapping()
    mapping.line = node.start_mark.line + 1
    mapping.key_lines = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if isinstance(key, (list, dict)) or key is None:
            raise yaml.constructor.ConstructorError(None, None, "a mapping key must be a plain word",
                                                    key_node.start_mark)
        key = str(key)
        if key in mapping:
            raise yaml.constructor.ConstructorError(None, None, f"repeated key '{key}'", key_node.start_mark)
        mapping[key] = loader.construct_object(value_node, deep=True)
        mapping.key_lines[key] = key_node.start_mark.line + 1
    return mapping


def _construct_sequence(loader, node):
    seq = _Sequence(loader.construct_object(child, deep=True) for child in node.value)
    seq.line = node.start_mark.line + 1
    return seq


_Loader.add_constructor("tag:yaml.org,2002:map", _construct_mapping)
_Loader.add_constructor("tag:yaml.org,2002:seq", _construct_sequence)


def parse(text: str, name: str):
    """The YAML document in `text` with line numbers kept; ConfigError names `name` and the line."""
    try:
        return yaml.load(text, Loader=_Loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f":{mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{name}{line}: malformed YAML: {exc.problem or exc}") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{name}: malformed YAML: {exc}") from None


def from_text(text: str, name: str = "<text>") -> "Section":
    """The top-level mapping of a YAML text; `name` stands for the file in messages."""
    data = parse(text, name)
    if not isinstance(data, dict):
        raise ConfigError(f"{name}: the top level must be a mapping of fields")
    return Section(name, data, "")


def read_text(path, error=None) -> str:
    """The UTF-8 text of file `path`; `error` (default ConfigError) with one line naming the file
    and why not: missing, a folder, unreadable, or not text (a binary file given by mistake)."""
    error = error or ConfigError
    try:
        return pathlib.Path(path).read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: cannot read the file: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at "
                    f"offset {exc.start}); is it the right file?") from None
    except OSError as exc:
        raise error(f"{path}: cannot read the file: {exc.strerror or exc}") from None


def load(path) -> "Section":
    """The top-level mapping of a YAML file."""
    return from_text(read_text(path), str(path))


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


_MISSING = object()


class Section:
    """A mapping of fields read strictly: every accessor remembers its key, finish() refuses the rest.
    The forms with a default return it for a missing or null field and still check a present one."""

    def __init__(self, file: str, data: dict, prefix: str):
        self.file = file
        self.data = data
        self.prefix = prefix
        self._read: set = set()
        self._children: list = []

    # -- naming and failing -------------------------------------------------
    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    @property
    def line(self) -> int:
        return getattr(self.data, "line", 0)

    def line_of(self, key: str) -> int:
        return getattr(self.data, "key_lines", {}).get(key, 0) or self.line

    def fail(self, key: str | None, what: str, line: int | None = None):
        """Raise ConfigError about `key` of this section (or the section itself when None); `line`,
        when given, is where the fault is (an entry of a list: `key` is then e.g. 'points[3]')."""
        if not line:
            line = self.line_of(key) if key is not None else self.line
        place = f"{self.file}:{line}" if line else self.file
        field = self.name(key) if key is not None else self.prefix
        raise ConfigError(f"{place}: field '{field}': {what}" if field else f"{place}: {what}")

    # -- access -------------------------------------------------------------
    def has(self, key: str) -> bool:
        self._read.add(key)
        return self.data.get(key) is not None

    def keys(self) -> list:
        return list(self.data.keys())

    def _value(self, key: str, default, check):
        """check(value) of a present field; the default for an absent one, which fails without one.
        A default is returned as given, unchecked."""
        if not self.has(key):
            if default is _MISSING:
                self.fail(key, "missing")
            return default
        return check(self.data[key])

    def raw(self, key: str, default=_MISSING):
        """The value as YAML gave it (for fields whose shape the caller checks itself)."""
        return self._value(key, default, lambda value: value)

    def number(self, key: str, default=_MISSING, *, low=-math.inf, high=math.inf) -> float:
        def check(value):
            if not _is_number(value):
                self.fail(key, f"must be a number, got {value!r}")
            if not math.isfinite(value):
                self.fail(key, f"must be finite, got {value}")
            if not low <= value <= high:
                self.fail(key, f"must lie in [{low:g}, {high:g}], got {value:g}")
            return float(value)
        return self._value(key, default, check)

    def positive(self, key: str, default=_MISSING) -> float:
        value = self.number(key, default)
        if value is not None and value <= 0:
            self.fail(key, f"must be positive, got {value:g}")
        return value

    def integer(self, key: str, default=_MISSING, *, low=-math.inf, high=math.inf) -> int:
        def check(value):
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(key, f"must be an integer, got {value!r}")
            if not low <= value <= high:
                self.fail(key, f"must lie in [{low:g}, {high:g}], got {value}")
            return value
        return self._value(key, default, check)

    def boolean(self, key: str, default=_MISSING) -> bool:
        def check(value):
            if not isinstance(value, bool):
                self.fail(key, f"must be true or false, got {value!r}")
            return value
        return self._value(key, default, check)

    def text(self, key: str, default=_MISSING) -> str:
        def check(value):
            if not isinstance(value, str) or not value:
                self.fail(key, f"must be a non-empty string, got {value!r}")
            return value
        return self._value(key, default, check)

    def choice(self, key: str, choices, default=_MISSING) -> str:
        value = self.text(key, default)
        if value not in choices:
            self.fail(key, f"must be one of {', '.join(map(str, choices))}, got {value!r}")
        return value

    def numbers(self, key: str, count: int | None = None, default=_MISSING) -> list:
        def check(value):
            if not isinstance(value, list) or (count is not None and len(value) != count):
                want = f"a list of {count} numbers" if count is not None else "a list of numbers"
                got = f"{len(value)} entries" if isinstance(value, list) else repr(value)
                self.fail(key, f"must be {want}, got {got}")
            for i, v in enumerate(value):
                if not _is_number(v) or not math.isfinite(v):
                    self.fail(key, f"entry {i} must be a finite number, got {v!r}")
            return [float(v) for v in value]
        return self._value(key, default, check)

    def texts(self, key: str, default=_MISSING) -> list:
        def check(value):
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                self.fail(key, f"must be a list of strings, got {value!r}")
            return list(value)
        return self._value(key, default, check)

    def section(self, key: str, default=_MISSING) -> "Section":
        def check(value):
            if not isinstance(value, dict):
                self.fail(key, f"must be a mapping of fields, got {value!r}")
            child = Section(self.file, value, self.name(key))
            self._children.append(child)
            return child
        return self._value(key, default, check)

    def sections(self, key: str, default=_MISSING) -> list:
        """A list of mappings, each a Section named `key[i]`."""
        def check(value):
            if not isinstance(value, list):
                self.fail(key, f"must be a list, got {value!r}")
            out = []
            for i, entry in enumerate(value):
                child = Section(self.file, entry if isinstance(entry, dict) else _Mapping(), f"{self.name(key)}[{i}]")
                if not isinstance(entry, dict):
                    child.data.line = getattr(value, "line", 0) or self.line_of(key)
                    child.fail(None, f"must be a mapping of fields, got {entry!r}")
                self._children.append(child)
                out.append(child)
            return out
        return self._value(key, default, check)

    def finish(self):
        """Refuse the first field present and never read, here and in every section read from here."""
        for key in self.data:
            if key not in self._read:
                self.fail(key, "unknown field (misspelt?)")
        for child in self._children:
            child.finish()
