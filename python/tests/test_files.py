"""workcell.files: a file is replaced whole or not at all, and no temporary file is left behind."""
import os

import pytest

from workcell.files import atomic_path, save_figure, write_atomically


def test_write_replaces_the_file_whole(tmp_path):
    target = tmp_path / "model.yaml"
    target.write_text("old\n")
    assert write_atomically(target, "new: 1\n") == target
    assert target.read_text() == "new: 1\n"
    write_atomically(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert os.listdir(tmp_path) == ["model.yaml"]


def test_a_writer_that_fails_half_way_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "index.yaml"
    target.write_text("demonstrations: [a, b]\n")
    with pytest.raises(RuntimeError, match="killed"):
        with atomic_path(target) as tmp:
            tmp.write_text("demonstrations: [a")      # half of the new content ...
            raise RuntimeError("killed")              # ... and the writer dies
    assert target.read_text() == "demonstrations: [a, b]\n"
    assert os.listdir(tmp_path) == ["index.yaml"]


def test_the_temporary_is_hidden_beside_the_target_and_no_reader_pattern_matches_it(tmp_path):
    """Same folder (rename(2) stays on one file system); ends in .tmp, so a writer killed before
    its rename leaves nothing a reader's *.yaml or *.lcmlog would take."""
    target = tmp_path / "index.yaml"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".index.yaml.") and tmp.suffix == ".tmp"
        assert not target.exists()                    # nothing visible until the rename
        tmp.write_bytes(b"demonstrations: []\n")
    assert target.read_bytes() == b"demonstrations: []\n"


def test_a_figure_is_saved_in_the_format_of_its_suffix(tmp_path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure = plt.figure(figsize=(1, 1))
    assert save_figure(figure, tmp_path / "a.png", dpi=20).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert save_figure(figure, tmp_path / "a.pdf").read_bytes()[:5] == b"%PDF-"
    plt.close(figure)
    assert sorted(os.listdir(tmp_path)) == ["a.pdf", "a.png"]


def test_a_missing_folder_is_an_error_and_leaves_nothing(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_atomically(tmp_path / "absent" / "x.json", "{}")
    assert os.listdir(tmp_path) == []


WRITER = """
import hashlib, sys
from workcell.files import write_atomically
target, i = sys.argv[1], 0
print("ready", flush=True)
while True:
    i += 1
    body = ("%d\\n" % i) * 40000
    write_atomically(target, body + hashlib.sha256(body.encode()).hexdigest() + "\\n")
"""


def test_a_writer_killed_at_random_moments_leaves_a_whole_file_every_time(tmp_path):
    """kill -9 of a process rewriting a ~300 KB file, 30 times at seeded random moments: the file
    is always one whole version (its last line is the SHA-256 of the rest), never a mix or a cut."""
    import hashlib
    import random
    import signal
    import subprocess
    import sys
    import time
    target = tmp_path / "model.yaml"
    rng = random.Random(30)
    versions = set()
    for _ in range(30):
        writer = subprocess.Popen([sys.executable, "-c", WRITER, str(target)], stdout=subprocess.PIPE, text=True)
        assert writer.stdout.readline() == "ready\n"
        time.sleep(rng.uniform(0.0, 0.03))
        writer.send_signal(signal.SIGKILL)
        writer.wait()
        writer.stdout.close()
        if not target.exists():
            continue                                  # killed before its first rename
        *body, digest = target.read_text().splitlines(keepends=True)
        assert hashlib.sha256("".join(body).encode()).hexdigest() + "\n" == digest
        versions.add(body[0])
    assert versions                                   # the kills did land after some writes
    leftovers = [p.name for p in tmp_path.iterdir() if p != target]
    assert all(n.startswith(".model.yaml.") and n.endswith(".tmp") for n in leftovers), leftovers
