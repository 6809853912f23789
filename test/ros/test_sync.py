"""The exact-time pairing (:mod:`viscobeam_ros.ros.sync`), without ROS."""

import pytest

from viscobeam_ros.ros.sync import ExactTimeSync


def test_a_set_completes_only_with_equal_stamps_in_any_order():
    sync = ExactTimeSync(("joint", "tip"))
    assert sync.add("joint", 10, "j10") is None
    assert sync.add("tip", 20, "t20") is None  # another tick: no set
    assert sync.add("tip", 10, "t10") == (10, {"joint": "j10", "tip": "t10"})
    assert sync.add("joint", 20, "j20") == (20, {"joint": "j20", "tip": "t20"})
    assert sync.completed == 2 and sync.dropped == 0 and sync.pending == 0


def test_mismatched_stamps_are_never_combined_and_are_counted():
    sync = ExactTimeSync(("joint", "tip"))
    emitted = []
    # joint_states at every tick, tip/position always one tick later: no pair ever forms
    for k in range(1, 6):
        for channel, stamp in (("joint", k), ("tip", k + 1)):
            out = sync.add(channel, stamp, (channel, stamp))
            if out is not None:
                emitted.append(out)
    assert all(out[1]["joint"][1] == out[1]["tip"][1] == out[0] for out in emitted)
    # every stamp 2..5 got both channels (tip of k-1, joint of k), in that order
    assert [out[0] for out in emitted] == [2, 3, 4, 5]
    # a newer set completing drops the older incomplete one (joint at stamp 1)
    assert sync.dropped == 1 and sync.pending == 1


def test_queue_overflow_drops_the_oldest():
    sync = ExactTimeSync(("a", "b"), queue_size=3)
    for stamp in range(5):
        assert sync.add("a", stamp, stamp) is None
    assert sync.pending == 3 and sync.dropped == 2
    assert sync.add("b", 0, 0) is None  # dropped already: starts a new pending set
    assert sync.add("b", 4, 4) == (4, {"a": 4, "b": 4})


def test_a_repeated_stamp_completes_again_and_a_second_value_replaces_the_first():
    sync = ExactTimeSync(("a", "b"))
    sync.add("a", 1, "first")
    sync.add("a", 1, "second")
    assert sync.add("b", 1, "b") == (1, {"a": "second", "b": "b"})
    sync.add("a", 1, "again")
    assert sync.add("b", 1, "b") == (1, {"a": "again", "b": "b"})


def test_bad_use_is_refused():
    with pytest.raises(ValueError):
        ExactTimeSync(())
    with pytest.raises(KeyError, match="unknown channel 'c'"):
        ExactTimeSync(("a",)).add("c", 0, 0)
