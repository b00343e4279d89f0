"""What every test of this checkout shares (python/tests and test, one pytest session).

Reading a log that carries its types generates Python classes from the log's .lcm texts into a
cache (workcell.logtypes.cache_dir). The tests, and the processes they start, use one cache of
their own for the session: a run starts from nothing, as on a fresh machine, and leaves the
user's cache alone."""
import os
import shutil
import tempfile

_made = []


def pytest_configure(config):
    if "WORKCELL_LOG_TYPES_CACHE" not in os.environ:
        _made.append(tempfile.mkdtemp(prefix="workcell-log-types-"))
        os.environ["WORKCELL_LOG_TYPES_CACHE"] = _made[-1]


def pytest_unconfigure(config):
    for folder in _made:
        shutil.rmtree(folder, ignore_errors=True)
