"""The learned skill model as a file and as the SKILL_MODEL message (`skill_model_t`).

A SkillModel is what rt_controller evaluates in its 1 kHz hybrid loop (rt_controller/src/gmr.hpp):
a Gaussian mixture over `dim = input_dim + output_dim` variables, inputs first, with K weights,
(K, dim) means and full (K, dim, dim) covariances, plus a name, the frame of its spatial
variables, the variable names and a version `seq`. Every way in — the constructor, a file, a
message — checks it by the controller's own rules (gmr.validate_mixture, and at most 16
components and 16 variables), so a model that loads here is one the controller accepts.

The file is YAML: a person can read and diff a learned model, it is the format of the project's
other configuration (scenes, gains), it loads without executing anything (safe_load, unlike a
pickle), and it is exact — every float is written as Python's shortest repr, which reads back as
the same double, so file -> message -> file gives the same bytes. (An .npz would be exact too, but
opaque, and its zip container is not byte-stable.) A model of 10 components over 12 variables is
about 35 kB.

    model = SkillModel.from_skill(skill, name="peg_in_hole", frame="tool",
                                  variable_names=["fx", "fy", "fz", "tx", "ty", "tz",
                                                  "vx", "vy", "vz", "wx", "wy", "wz"])
    model.save("peg.skill.yaml");  SkillModel.load("peg.skill.yaml")
    lc.publish("SKILL_MODEL", model.encode());  SkillModel.decode(data)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from workcell import lcmtypes

from .gmr import GmrSkill, validate_mixture

FILE_FORMAT = "workcell-skill-model"
FILE_VERSION = 1
MAX_COMPONENTS = 16  # rt_controller's GmrModel::kMaxComponents
MAX_DIM = 16         # rt_controller's GmrModel::kMaxDim (input_dim + output_dim)
CHANNEL = "SKILL_MODEL"

_FIELDS = ("format", "version", "name", "frame", "seq", "utime", "input_dim", "output_dim", "variable_names",
           "weights", "means", "covariances")


class SkillModelError(ValueError):
    """A skill model that rt_controller would refuse, or a file or message that is not one."""


@dataclass(frozen=True, eq=False)
class SkillModel:
    name: str
    frame: str
    variable_names: tuple
    input_dim: int
    weights: np.ndarray      # (K,)
    means: np.ndarray        # (K, dim)
    covariances: np.ndarray  # (K, dim, dim)
    seq: int = 0
    utime: int = 0
    _skill: GmrSkill = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise SkillModelError(f"name: expected a non-empty string, got {self.name!r}")
        if not isinstance(self.frame, str):
            raise SkillModelError(f"frame: expected a string, got {self.frame!r}")
        for what in ("seq", "utime", "input_dim"):
            if not isinstance(getattr(self, what), (int, np.integer)) or isinstance(getattr(self, what), bool):
                raise SkillModelError(f"{what}: expected an integer, got {getattr(self, what)!r}")
        try:
            w, mu, S = validate_mixture(self.weights, self.means, self.covariances, int(self.input_dim))
        except ValueError as e:
            raise SkillModelError(f"skill model '{self.name}': {e}") from None
        K, D = mu.shape
        if K > MAX_COMPONENTS or D > MAX_DIM:
            raise SkillModelError(f"skill model '{self.name}': {K} components over {D} variables; rt_controller takes at "
                                  f"most {MAX_COMPONENTS} components and {MAX_DIM} variables")
        names = tuple(self.variable_names)
        if len(names) != D or not all(isinstance(n, str) and n for n in names):
            raise SkillModelError(f"variable_names: expected {D} non-empty names (inputs, then outputs), got {list(names)}")
        for attr, value in (("weights", w), ("means", mu), ("covariances", S), ("variable_names", names),
                            ("input_dim", int(self.input_dim)), ("seq", int(self.seq)), ("utime", int(self.utime))):
            object.__setattr__(self, attr, value)
        for a in (w, mu, S):
            a.flags.writeable = False  # frozen means frozen: the arrays too

    # ---- shape

    @property
    def num_components(self) -> int:
        return len(self.weights)

    @property
    def dim(self) -> int:
        return self.means.shape[1]

    @property
    def output_dim(self) -> int:
        return self.dim - self.input_dim

    def __eq__(self, other) -> bool:
        if not isinstance(other, SkillModel):
            return NotImplemented
        return (self.name, self.frame, self.variable_names, self.input_dim, self.seq, self.utime) == \
               (other.name, other.frame, other.variable_names, other.input_dim, other.seq, other.utime) and \
            all(np.array_equal(a, b) for a, b in ((self.weights, other.weights), (self.means, other.means),
                                                  (self.covariances, other.covariances)))

    def next_version(self, **changes) -> "SkillModel":
        """The same skill relearned: seq + 1, utime now, and any fields given."""
        changes.setdefault("utime", _now_us())
        return replace(self, seq=self.seq + 1, **changes)

    # ---- the regression

    @classmethod
    def from_skill(cls, skill: GmrSkill, *, name: str, frame: str, variable_names, seq: int = 0,
                   utime: int | None = None) -> "SkillModel":
        """The model of a fitted GmrSkill."""
        if not skill.fitted():
            raise SkillModelError("the GmrSkill is not fitted")
        return cls(name=name, frame=frame, variable_names=tuple(variable_names), input_dim=skill.input_dim_,
                   weights=skill.weights_, means=skill.means_, covariances=skill.covariances_, seq=seq,
                   utime=_now_us() if utime is None else utime)

    def skill(self) -> GmrSkill:
        """The GmrSkill that evaluates this model (5.17), built once."""
        if self._skill is None:
            object.__setattr__(self, "_skill", GmrSkill.from_mixture(self.weights, self.means, self.covariances,
                                                                     self.input_dim))
        return self._skill

    def predict(self, X) -> np.ndarray:
        return self.skill().predict(X)

    # ---- the LCM message

    def to_message(self):
        """This model as a skill_model_t."""
        m = lcmtypes.skill_model_t()
        m.utime, m.seq, m.name, m.frame = self.utime, self.seq, self.name, self.frame
        m.num_components, m.input_dim, m.output_dim, m.dim = self.num_components, self.input_dim, self.output_dim, self.dim
        m.variable_names = list(self.variable_names)
        m.weights = self.weights.tolist()
        m.means = self.means.tolist()
        m.covariances = self.covariances.tolist()
        return m

    @classmethod
    def from_message(cls, m) -> "SkillModel":
        """The model in a skill_model_t, checked (its array sizes against its dimensions, then the mixture)."""
        K, D = m.num_components, m.dim
        if D != m.input_dim + m.output_dim:
            raise SkillModelError(f"skill_model_t '{m.name}': dim = {D} but input_dim + output_dim = {m.input_dim + m.output_dim}")
        if K < 1 or D < 2:
            raise SkillModelError(f"skill_model_t '{m.name}': num_components = {K}, dim = {D}; need >= 1 and >= 2")
        sizes = (len(m.weights), len(m.means), len(m.covariances))
        if sizes != (K, K, K) or len(m.variable_names) != D or any(len(r) != D for r in m.means) or \
                any(len(c) != D or any(len(r) != D for r in c) for c in m.covariances):
            raise SkillModelError(f"skill_model_t '{m.name}': the arrays do not have the sizes num_components = {K}, dim = {D} say")
        return cls(name=m.name, frame=m.frame, variable_names=tuple(m.variable_names), input_dim=m.input_dim,
                   weights=np.array(m.weights, dtype=float), means=np.array(m.means, dtype=float),
                   covariances=np.array(m.covariances, dtype=float), seq=m.seq, utime=m.utime)

    def encode(self) -> bytes:
        """The encoded skill_model_t, for lcm.publish(CHANNEL, ...)."""
        return self.to_message().encode()

    @classmethod
    def decode(cls, data: bytes) -> "SkillModel":
        """The model in an encoded skill_model_t; SkillModelError for a truncated, foreign or bad packet."""
        try:
            m = lcmtypes.decode(data, lcmtypes.skill_model_t)
        except ValueError as e:
            raise SkillModelError(f"not a skill_model_t packet: {e}") from None
        return cls.from_message(m)

    # ---- the file

    def to_yaml(self) -> str:
        doc = {
            "format": FILE_FORMAT, "version": FILE_VERSION, "name": self.name, "frame": self.frame,
            "seq": self.seq, "utime": self.utime, "input_dim": self.input_dim, "output_dim": self.output_dim,
            "variable_names": list(self.variable_names), "weights": self.weights.tolist(),
            "means": self.means.tolist(), "covariances": self.covariances.tolist(),
        }
        header = "# workcell skill model: a Gaussian mixture over inputs then outputs (docs/learning.md)\n"
        return header + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120)

    def save(self, path) -> Path:
        """Write the model to `path` (YAML); the file is replaced whole, never left half written."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_yaml())
        tmp.replace(path)
        return path

    @classmethod
    def from_yaml(cls, text: str, source: str = "skill model") -> "SkillModel":
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise SkillModelError(f"{source}: not YAML ({e})") from None
        if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
            raise SkillModelError(f"{source}: not a workcell skill model (expected 'format: {FILE_FORMAT}')")
        if doc.get("version") != FILE_VERSION:
            raise SkillModelError(f"{source}: version {doc.get('version')!r}, this reader knows version {FILE_VERSION}")
        missing = [f for f in _FIELDS if f not in doc]
        if missing:
            raise SkillModelError(f"{source}: missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
        unknown = sorted(set(doc) - set(_FIELDS))
        if unknown:
            raise SkillModelError(f"{source}: unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}")
        try:
            model = cls(name=doc["name"], frame=doc["frame"], variable_names=tuple(doc["variable_names"] or ()),
                        input_dim=doc["input_dim"], weights=_numbers(doc, "weights", 1),
                        means=_numbers(doc, "means", 2), covariances=_numbers(doc, "covariances", 3),
                        seq=doc["seq"], utime=doc["utime"])
        except SkillModelError as e:
            raise SkillModelError(f"{source}: {e}") from None
        if doc["output_dim"] != model.output_dim:
            raise SkillModelError(f"{source}: output_dim = {doc['output_dim']!r}, but the means have "
                                  f"{model.dim} variables of which {model.input_dim} inputs")
        return model

    @classmethod
    def load(cls, path) -> "SkillModel":
        """The model in file `path`; SkillModelError naming the file and what is wrong."""
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as e:
            raise SkillModelError(f"{path}: cannot read ({e.strerror})") from None
        return cls.from_yaml(text, str(path))


def _numbers(doc: dict, key: str, ndim: int) -> np.ndarray:
    try:
        a = np.array(doc[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise SkillModelError(f"{key}: not a regular array of numbers") from None
    if a.ndim != ndim:
        raise SkillModelError(f"{key}: expected {ndim} nested levels of numbers, got shape {a.shape}")
    return a


def _now_us() -> int:
    return time.time_ns() // 1000
