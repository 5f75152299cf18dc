from twolink_core.graph.health import ERROR
from twolink_core.graph.health import OK
from twolink_core.graph.health import WARN
from twolink_core.graph.health import ProblemLog
from twolink_core.graph.health import RateMeter


def test_a_problem_raises_the_level_for_a_window_then_it_is_ok_again():
    log = ProblemLog()
    assert log.level(0.0, 2.0) == OK
    log.record('stall', 'no x for 1 s', WARN, 10.0)
    log.record('watchdog', '0 V', ERROR, 10.5)
    log.record('stall', 'no x for 2 s', WARN, 11.0)
    assert log.level(11.0, 2.0) == ERROR
    assert [k for k, _ in log.active(11.0, 2.0)] == ['watchdog', 'stall']
    assert log.problems['stall'].count == 2 and log.problems['stall'].text == 'no x for 2 s'
    assert log.level(12.9, 2.0) == WARN            # the error is older than the window
    assert log.level(13.1, 2.0) == OK


def test_rates_between_readings():
    meter = RateMeter()
    assert meter.update({'a': 5}, 0.0) == {'a': 0.0}
    assert meter.update({'a': 1005, 'b': 10}, 1.0) == {'a': 1000.0, 'b': 10.0}
