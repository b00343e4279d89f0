"""The demo's view part without a cell or a browser: its place among the parts, and the helpers
that pick the drag's moment from the log and the logged joints a playback must show."""
import numpy as np
import pytest

from workcell.demo import PARTS, PART_NAMES, select, view


def test_the_view_part_follows_programming_and_runs_in_quick():
    assert PART_NAMES.index("view") == PART_NAMES.index("programming") + 1
    assert "view" in [p.name for p in select(None, quick=True)]
    assert PARTS[PART_NAMES.index("view")].chapter.startswith("ch. 3.4")


def test_first_time_at_is_the_first_sample_within_the_tolerance():
    times = [0.0, 0.1, 0.2, 0.3]
    positions = [[0, 0, 0], [0, 0.02, 0], [0, 0.05, 0], [0, 0.05, 0]]
    assert view.first_time_at(times, positions, [0, 0.05, 0], 1e-4) == 0.2
    assert view.first_time_at(times, positions, [0, 0.0205, 0], 1e-3) == 0.1
    assert view.first_time_at(times, positions, [1, 0, 0], 1e-3) is None
    assert view.first_time_at([], [], [0, 0, 0], 1.0) is None


def test_joints_at_is_the_newest_sample_at_or_before_t():
    times = [1.0, 2.0, 3.0]
    joints = np.arange(18, dtype=float).reshape(3, 6)
    np.testing.assert_array_equal(view.joints_at(times, joints, 2.0), joints[1])   # at a sample: that one
    np.testing.assert_array_equal(view.joints_at(times, joints, 2.999), joints[1])
    np.testing.assert_array_equal(view.joints_at(times, joints, 9.0), joints[2])
    with pytest.raises(ValueError, match="no sample"):
        view.joints_at(times, joints, 0.5)


def test_check_times_are_before_during_and_after_the_drag():
    assert view.check_times(20.0, 7.5) == [5.0, 7.5, 19.0]
    assert view.check_times(20.0) == [5.0, 10.0, 19.0]          # no drag found: the middle
    assert view.check_times(20.0, 30.0)[1] == 20.0               # clamped to the log
