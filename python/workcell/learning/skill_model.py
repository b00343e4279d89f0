"""The learned skill model as a file and as the SKILL_MODEL message (`skill_model_t`).

A SkillModel is what rt_controller evaluates in its 1 kHz hybrid loop: a Gaussian mixture over
inputs then outputs, with a name, the frame of its spatial variables, the variable names and a
version `seq`. Every way in (the constructor, a file, a message) checks it by the controller's own
rules, so a model that loads here is one the controller accepts. Why the file is YAML and what
reading refuses: docs/learning.md, section 4.

    model = SkillModel.from_skill(skill, name="peg_in_hole", frame="tool", variable_names=NAMES)
    model.save("peg.skill.yaml");  SkillModel.load("peg.skill.yaml")
    lc.publish("SKILL_MODEL", model.encode());  SkillModel.decode(data)
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import yaml

from workcell import config, lcmtypes
from workcell.files import write_atomically

from .gmr import GmrSkill, validate_mixture

FILE_FORMAT = "workcell-skill-model"
FILE_VERSION = 1
CHANNEL = "SKILL_MODEL"


class SkillModelError(ValueError):
    """A skill model that rt_controller would refuse, or a file or message that is not one. A check of
    the model itself names the `field` it refuses and `what` is wrong with it, for the file's reader."""

    def __init__(self, message: str, field: str | None = None, what: str | None = None):
        super().__init__(message)
        self.field, self.what = field, what or message


def _refuse(field: str, what: str, model: str | None = None, message: str | None = None) -> SkillModelError:
    """The error about `field`; outside a file it reads `field: what`, or `skill model 'name': message`."""
    text = f"skill model '{model}': {message or what}" if model else f"{field}: {what}"
    return SkillModelError(text, field, what)


def _mixture_error(message: str, model: str) -> SkillModelError:
    """An error of gmr.validate_mixture, with the field it is about: its messages open with the field
    ("weights: ...", "input_dim = 0: ...") or with the component ("component 2: covariance ...")."""
    for key in ("weights", "means", "covariances", "input_dim"):
        if message.startswith(key):
            return _refuse(key, message.removeprefix(key + ": "), model, message)
    if "components over" in message:   # the loop's limits (gmr.MAX_COMPONENTS, MAX_DIM): the means' shape
        return _refuse("means", message, model)
    for word, key in (("covariance", "covariances"), ("weight", "weights"), ("mean", "means")):
        if word in message:
            return _refuse(key, message, model)
    return _refuse("weights", message, model)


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
            raise _refuse("name", f"expected a non-empty string, got {self.name!r}")
        if not isinstance(self.frame, str):
            raise _refuse("frame", f"expected a string, got {self.frame!r}")
        for what in ("seq", "utime", "input_dim"):
            if not isinstance(getattr(self, what), (int, np.integer)) or isinstance(getattr(self, what), bool):
                raise _refuse(what, f"expected an integer, got {getattr(self, what)!r}")
        try:
            w, mu, S = validate_mixture(self.weights, self.means, self.covariances, int(self.input_dim))
        except ValueError as e:
            raise _mixture_error(str(e), self.name) from None
        D = mu.shape[1]
        names = tuple(self.variable_names)
        if len(names) != D or not all(isinstance(n, str) and n for n in names):
            raise _refuse("variable_names", f"expected {D} non-empty names (inputs, then outputs), got {list(names)}")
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
        return write_atomically(path, self.to_yaml())

    @classmethod
    def from_yaml(cls, text: str, source: str = "skill model") -> "SkillModel":
        """The model in a YAML text (`source` names it in errors), read strictly through workcell.config:
        every error is `file:line: field 'a': what`, an unknown field is refused."""
        try:
            return cls._read(config.from_text(text, source))
        except config.ConfigError as e:
            raise SkillModelError(str(e)) from None

    @classmethod
    def _read(cls, root) -> "SkillModel":
        if root.text("format") != FILE_FORMAT:
            root.fail("format", f"not a workcell skill model: expected '{FILE_FORMAT}', got '{root.text('format')}'")
        if root.integer("version") != FILE_VERSION:
            root.fail("version", f"this reader knows version {FILE_VERSION}, got {root.integer('version')}")
        frame = root.raw("frame")
        if not isinstance(frame, str):
            root.fail("frame", f"must be text, got {frame!r}")
        fields = dict(name=root.text("name"), frame=frame, seq=root.integer("seq"), utime=root.integer("utime"),
                      input_dim=root.integer("input_dim"), variable_names=tuple(root.texts("variable_names")),
                      weights=_numbers(root, "weights", 1), means=_numbers(root, "means", 2),
                      covariances=_numbers(root, "covariances", 3))
        output_dim = root.integer("output_dim")
        root.finish()
        try:
            model = cls(**fields)
        except SkillModelError as e:
            root.fail(e.field, e.what)
        if output_dim != model.output_dim:
            root.fail("output_dim", f"{output_dim}, but the means have {model.dim} variables of which "
                                    f"{model.input_dim} inputs")
        return model

    @classmethod
    def load(cls, path) -> "SkillModel":
        """The model in file `path`; SkillModelError naming the file and what is wrong."""
        return cls.from_yaml(config.read_text(path, SkillModelError), str(path))


def _numbers(root, key: str, ndim: int) -> np.ndarray:
    try:
        a = np.array(root.raw(key), dtype=np.float64)
    except (TypeError, ValueError):
        root.fail(key, "not a regular array of numbers")
    if a.ndim != ndim:
        root.fail(key, f"expected {ndim} nested levels of numbers, got shape {a.shape}")
    return a


def _now_us() -> int:
    return time.time_ns() // 1000
