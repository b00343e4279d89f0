"""learning.pipeline.read_index: a demonstration set's index.yaml read strictly (workcell.config)."""
import pytest

from workcell.learning import pipeline
from workcell.learning.pipeline import LearnError

INDEX = """\
generator: workcell.demonstration.generate
scenes: {insertion: sim_bridge/scenes/demonstration.yaml}
demonstrations:
  - {file: insertion-000.lcmlog, task: insertion, demonstration: 0, labelled: true, seed: 1, checks: {}}
  - {file: insertion-001.lcmlog, task: insertion, demonstration: 1, labelled: false}
failed_attempts: []
"""


def test_the_index_gives_scenes_and_entries(tmp_path):
    (tmp_path / "index.yaml").write_text(INDEX)
    header, entries = pipeline.read_index(tmp_path)
    assert header == {"scenes": {"insertion": "sim_bridge/scenes/demonstration.yaml"}}
    assert [(e.path.name, e.task, e.number, e.labelled) for e in entries] == [
        ("insertion-000.lcmlog", "insertion", 0, True), ("insertion-001.lcmlog", "insertion", 1, False)]


@pytest.mark.parametrize("edit, expected", [
    (("labelled: false}", "labeled: false}"), r"index.yaml:5: field 'demonstrations\[1\].labeled': unknown field"),
    (("failed_attempts: []", "failed_atempts: []"), r"index.yaml:6: field 'failed_atempts': unknown field"),
    (("labelled: true,", "labelled: 3,"), r"index.yaml:4: field 'demonstrations\[0\].labelled': must be true or false"),
    (("demonstration: 1,", "demonstration: one,"), r"field 'demonstrations\[1\].demonstration': must be an integer"),
])
def test_a_misspelt_or_wrong_field_is_refused_naming_line_and_field(tmp_path, edit, expected):
    (tmp_path / "index.yaml").write_text(INDEX.replace(*edit))
    with pytest.raises(LearnError, match=expected):
        pipeline.read_index(tmp_path)
