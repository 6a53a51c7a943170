"""Garbage collection in a timed loop's spare time (``runtime.loop_gc``, issue 12): automatic collection off
while the loop ticks, the youngest generation collected after a period's work when it is due and the period
has the slack (or anyway when it is far overdue), CPython's own collection back once the loop ends."""
import gc
import weakref

import pytest

from ehas_plant.runtime.loop_gc import GC_OVERDUE_FACTOR, GC_SLACK_S, SlackCollector, slack_collector


class Node:
    """A reference cycle's member."""


@pytest.fixture
def collector():
    gc.collect()
    c = SlackCollector()
    c.start()
    yield c
    c.release()


def _fill(n):
    """``n`` new container objects kept alive (the young count grows by about n)."""
    return [[] for _ in range(n)]


def test_start_turns_automatic_collection_off_and_release_restores_it():
    assert gc.isenabled()
    c = SlackCollector()
    c.start()
    c.start()
    assert not gc.isenabled()
    c.release()
    assert gc.isenabled()
    c.release()
    assert gc.isenabled()


def test_a_due_collection_waits_for_the_slack_and_frees_a_young_cycle(collector):
    a, b = Node(), Node()
    a.other, b.other = b, a
    gone = weakref.ref(a)
    del a, b
    keep = _fill(collector.threshold)
    assert not collector.after_period(GC_SLACK_S / 2)          # due, but no time in this period
    assert gone() is not None
    assert collector.after_period(GC_SLACK_S * 2)              # the next period has the slack
    assert gone() is None and collector.collections == 1 and collector.overdue == 0
    assert gc.get_count()[0] < collector.threshold
    assert not collector.after_period(GC_SLACK_S * 2)          # nothing due now
    del keep


def test_below_the_threshold_nothing_is_collected(collector):
    assert gc.get_count()[0] < collector.threshold
    assert not collector.after_period(1.0)
    assert collector.collections == 0


def test_a_far_overdue_collection_is_made_without_slack(collector):
    keep = _fill(GC_OVERDUE_FACTOR * collector.threshold)
    assert collector.after_period(0.0)
    assert collector.collections == collector.overdue == 1
    del keep


def test_the_environment_chooses_the_collector():
    assert isinstance(slack_collector({}), SlackCollector)
    assert isinstance(slack_collector({'EHAS_LOOP_GC': 'slack'}), SlackCollector)
    assert slack_collector({'EHAS_LOOP_GC': 'auto'}) is None
    with pytest.raises(ValueError, match='EHAS_LOOP_GC'):
        slack_collector({'EHAS_LOOP_GC': 'sometimes'})
