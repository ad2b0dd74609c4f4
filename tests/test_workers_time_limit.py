"""``workers.time_limit``: a shape past its limit always fails, even where the alarm lands in code
that cannot raise (CI saw one land in hypothesis's gc callback, and the shape finished)."""

from __future__ import annotations

import sys
import time

import pytest

from shapehandles.data.workers import TimedOut, time_limit


def spin(seconds: float) -> None:
    t = time.perf_counter()
    while time.perf_counter() - t < seconds:
        pass


class SlowFinaliser:
    """Its ``__del__`` outlasts the limit: the alarm lands there, where Python ignores exceptions."""

    def __del__(self) -> None:
        spin(0.3)


def test_a_plain_overrun_raises():
    with pytest.raises(TimedOut):
        with time_limit(0.05):
            spin(1.0)


class Raiser:
    def __del__(self) -> None:
        raise ValueError("not ours")


def test_an_alarm_swallowed_in_a_finaliser_still_fails_the_body():
    with pytest.raises(TimedOut):
        with time_limit(0.05):
            SlowFinaliser()  # dropped at once: the alarm fires inside its __del__ and is ignored there


def test_a_swallowed_alarm_prints_nothing_and_other_unraisables_still_do():
    seen: list = []
    before = sys.unraisablehook
    sys.unraisablehook = seen.append
    try:
        with pytest.raises(TimedOut):
            with time_limit(0.05):
                SlowFinaliser()
        assert sys.unraisablehook == seen.append  # restored
        with time_limit(5.0):
            Raiser()  # not ours: it reaches the hook that was set
    finally:
        sys.unraisablehook = before
    assert [type(u.exc_value) for u in seen] == [ValueError]


def test_a_body_within_its_limit_is_left_alone():
    with time_limit(5.0):
        spin(0.01)
