"""The strict configuration reader: what it accepts, and that refusals name file, line and field."""
import pytest

from workcell import config
from workcell.config import ConfigError


def test_reads_fields_defaults_and_nested_sections():
    root = config.from_text("a: 1.5\nn: 3\nflag: true\nname: x\nv: [1, 2, 3]\nsub: {b: 2}\n", "c.yaml")
    assert root.number("a") == 1.5
    assert root.integer("n") == 3
    assert root.boolean("flag") is True
    assert root.text("name") == "x"
    assert root.numbers("v", 3) == [1.0, 2.0, 3.0]
    assert root.section("sub").number("b") == 2.0
    assert root.number("absent", 7.0) == 7.0
    root.finish()


def test_a_misspelt_key_is_refused_with_file_line_and_field():
    root = config.from_text("stream_timeout: 0.5\nstream_timout: 0.5\n", "c.yaml")
    root.number("stream_timeout", 0.1)
    with pytest.raises(ConfigError, match=r"^c\.yaml:2: field 'stream_timout': unknown field"):
        root.finish()


def test_unknown_keys_of_nested_sections_and_list_entries_are_refused():
    root = config.from_text("limits:\n  velocity: 1\n  accel: 2\n", "c.yaml")
    root.section("limits").number("velocity")
    with pytest.raises(ConfigError, match=r"^c\.yaml:3: field 'limits\.accel': unknown"):
        root.finish()
    root = config.from_text("bodies:\n  - {name: a}\n  - {name: b, mas: 2}\n", "c.yaml")
    for body in root.sections("bodies"):
        body.text("name")
    with pytest.raises(ConfigError, match=r"^c\.yaml:3: field 'bodies\[1\]\.mas': unknown"):
        root.finish()


@pytest.mark.parametrize("text, read, message", [
    ("a: hello\n", lambda s: s.number("a"), r"c\.yaml:1: field 'a': must be a number"),
    ("a: .nan\n", lambda s: s.number("a"), r"must be finite"),
    ("a: true\n", lambda s: s.number("a"), r"must be a number"),
    ("a: 2.5\n", lambda s: s.integer("a"), r"must be an integer"),
    ("a: [1, 2]\n", lambda s: s.numbers("a", 3), r"a list of 3 numbers, got 2 entries"),
    ("a: 5\n", lambda s: s.number("a", low=0, high=1), r"must lie in \[0, 1\], got 5"),
    ("m: fast\n", lambda s: s.choice("m", ["exact", "approx"]), r"must be one of exact, approx"),
    ("b: 1\n", lambda s: s.number("a"), r"c\.yaml:1: field 'a': missing"),
])
def test_wrong_kinds_are_refused(text, read, message):
    with pytest.raises(ConfigError, match=message):
        read(config.from_text(text, "c.yaml"))


def test_malformed_repeated_and_non_mapping_documents_are_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"c\.yaml:\d+: malformed YAML"):
        config.from_text("a: [1, 2\n", "c.yaml")
    with pytest.raises(ConfigError, match=r"repeated key 'a'"):
        config.from_text("a: 1\na: 2\n", "c.yaml")
    with pytest.raises(ConfigError, match=r"top level must be a mapping"):
        config.from_text("- 1\n", "c.yaml")
    with pytest.raises(ConfigError, match=r"cannot read the file"):
        config.load(tmp_path / "absent.yaml")
