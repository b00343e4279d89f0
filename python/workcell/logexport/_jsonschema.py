"""workcell.logexport._jsonschema: an LCM message as JSON that Foxglove shows, and the JSON schema
of its type — both from the lcm-gen class (`__slots__`, `__typenames__`, `__dimensions__`), so a
type embedded in a log gets the same treatment as one of this build.

The mapping (Foxglove's JSON support refuses a list inside a list):

    int8..int64          integer
    float, double        number; null where the value is NaN or infinite (JSON has neither). The
                         schema says "number" alone, since Foxglove's reader of JSON schemas takes
                         one type per field; its description names the null, and check() takes it
    boolean              boolean
    string               string
    byte arrays          one base64 string of all their bytes (row-major), contentEncoding base64
    a nested struct      an object with its own properties
    a 1-D array          a list of the element
    an N-D array         one flat list, row-major; its schema description gives the shape
                         (e.g. "shape [num_knots][num_joints], row-major")

    plan = JsonPlan(cls, resolve)      resolve(name) -> the class of a nested type, or None
    plan.schema()                      the JSON schema (a dict)
    plan.encode(msg)                   the message as UTF-8 JSON bytes
"""
from __future__ import annotations

import base64
import json
import math

_INTEGERS = frozenset({"int8_t", "int16_t", "int32_t", "int64_t"})
_FLOATS = frozenset({"float", "double"})
_PRIMITIVES = _INTEGERS | _FLOATS | {"boolean", "string", "byte"}
MAX_DEPTH = 16   # nested struct depth a plan follows (lcm has no recursion; a crafted type might)
NON_FINITE = "null: NaN or infinite"


class JsonPlanError(ValueError):
    """A class whose fields cannot be mapped (a nested type that cannot be found, too deep)."""


class JsonPlan:
    """How one lcm-gen class becomes JSON; see the module docstring."""

    def __init__(self, cls, resolve, depth=0):
        if depth > MAX_DEPTH:
            raise JsonPlanError(f"{cls.__name__}: structs nested more than {MAX_DEPTH} deep")
        self.cls = cls
        self.fields = []   # (name, lcm type, dims or None, nested JsonPlan or None)
        for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__):
            nested = None
            if typename not in _PRIMITIVES:
                nested_cls = resolve(typename)
                if nested_cls is None:
                    raise JsonPlanError(f"{cls.__name__}.{name}: no class for its type {typename}")
                nested = JsonPlan(nested_cls, resolve, depth + 1)
            self.fields.append((name, typename, list(dims) if dims else None, nested))

    # -- the schema ------------------------------------------------------------------------------
    def schema(self, title=None):
        """The JSON schema (draft 2020-12 subset: type, properties, items, required) of encode's
        output."""
        props = {}
        for name, typename, dims, nested in self.fields:
            element = nested.schema() if nested is not None else _primitive_schema(typename)
            if dims is None:
                props[name] = element
            elif typename == "byte":
                props[name] = {"type": "string", "contentEncoding": "base64",
                               "description": "bytes " + _shape(dims) + ", base64"}
            else:
                props[name] = {"type": "array", "items": element}
                if len(dims) > 1:
                    props[name]["description"] = "shape " + _shape(dims) + ", row-major, flattened"
        out = {"type": "object", "properties": props, "required": [f[0] for f in self.fields]}
        if title:
            out["$schema"] = "https://json-schema.org/draft/2020-12/schema"
            out["title"] = title
        return out

    # -- a message -------------------------------------------------------------------------------
    def to_jsonable(self, msg):
        """A dict of `msg` following the mapping (floats left as they are; see encode)."""
        out = {}
        for name, typename, dims, nested in self.fields:
            value = getattr(msg, name)
            if dims is None:
                out[name] = nested.to_jsonable(value) if nested is not None else value
            elif typename == "byte":
                out[name] = base64.b64encode(_flat_bytes(value, len(dims))).decode("ascii")
            else:
                flat = _flatten(value, len(dims)) if len(dims) > 1 else value
                out[name] = ([nested.to_jsonable(v) for v in flat] if nested is not None
                             else list(flat))
        return out

    def encode(self, msg):
        """`msg` as UTF-8 JSON bytes; NaN and infinities become null."""
        obj = self.to_jsonable(msg)
        try:
            text = json.dumps(obj, allow_nan=False, separators=(",", ":"))
        except ValueError:           # a NaN or an infinity somewhere: rare, so checked only then
            text = json.dumps(_finite(obj), allow_nan=False, separators=(",", ":"))
        return text.encode("utf-8")


def _primitive_schema(typename):
    if typename in _INTEGERS or typename == "byte":
        return {"type": "integer"}
    if typename in _FLOATS:
        return {"type": "number", "description": NON_FINITE}
    return {"type": "boolean" if typename == "boolean" else "string"}


def _shape(dims):
    return "".join(f"[{d}]" for d in dims)


def _flatten(value, ndims):
    """A nested list `ndims` deep as one flat list, row-major."""
    for _ in range(ndims - 1):
        value = [x for row in value for x in row]
    return value


def _flat_bytes(value, ndims):
    """lcm-gen gives a byte array as bytes (1-D) or lists of bytes (N-D): all of it, row-major."""
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if ndims > 1 and value and not isinstance(value[0], (bytes, bytearray, list)):
        return bytes(value)
    return b"".join(_flat_bytes(v, ndims - 1) for v in value)


def _finite(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return obj


def check(instance, schema, path="$"):
    """[str]: where `instance` breaks `schema` (the subset JsonPlan.schema writes: type, properties,
    required, items, contentEncoding base64; null for a number described NON_FINITE), and every
    list inside a list; empty when it fits.
    For tests and for a reader that wants to check an export without a JSON schema library."""
    problems = []
    types = schema.get("type")
    types = types if isinstance(types, list) else [types]
    kind = _kind(instance)
    if kind == "null" and "number" in types and schema.get("description") == NON_FINITE:
        return []
    if kind not in types and not (kind == "integer" and "number" in types):
        return [f"{path}: {kind}, the schema says {'/'.join(types)}"]
    if kind == "object":
        for name in schema.get("required", ()):
            if name not in instance:
                problems.append(f"{path}.{name}: missing")
        props = schema.get("properties", {})
        for name, value in instance.items():
            if name not in props:
                problems.append(f"{path}.{name}: not in the schema")
            else:
                problems += check(value, props[name], f"{path}.{name}")
    elif kind == "array":
        for i, value in enumerate(instance):
            if isinstance(value, list):
                problems.append(f"{path}[{i}]: a list inside a list")
            else:
                problems += check(value, schema.get("items", {}), f"{path}[{i}]")
    elif kind == "string" and schema.get("contentEncoding") == "base64":
        try:
            base64.b64decode(instance, validate=True)
        except ValueError:
            problems.append(f"{path}: not base64")
    return problems


def _kind(value):
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "number"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "object"
    return type(value).__name__
