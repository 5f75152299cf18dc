"""The virtual MCU's clock (twolink_hardware.mcu_sim.VirtualMcu.serve): a tick loop woken
late replays the ticks it missed as a microcontroller's timer would have run them (the
host's bytes to the tick due last), and one woken later than REPLAY_MAX_MS integrates
the missed plant steps and runs the firmware once, so that a hung simulator does not
trip the watchdog as a silent host would."""
import threading

from twolink_core.parameter_file import build_scenario
from twolink_hardware import mcu_sim


def test_a_late_wakeup_replays_its_ticks_and_a_hung_one_does_not(monkeypatch):
    link = mcu_sim.PtyLink()
    try:
        mcu = mcu_sim.VirtualMcu(build_scenario(None, []), link, log=lambda _text: None)
        clock_us = [0]
        late_us = iter([0, 5000, 50_000])              # how late each wake-up comes
        calls = []
        stop = threading.Event()

        def tick(now_us, plant_steps=1, receive=True):
            calls.append((now_us, plant_steps, receive))
            if len(calls) == 9:
                stop.set()

        def sleep(seconds):
            clock_us[0] += round(seconds * 1e6) + next(late_us, 0)

        mcu.now_us = lambda: clock_us[0]
        mcu.tick = tick
        monkeypatch.setattr(mcu_sim.time, 'sleep', sleep)
        mcu.serve(stop)
    finally:
        link.close()
    assert mcu_sim.REPLAY_MAX_MS < 50                   # the firmware's shortest watchdog
    replayed = [(t, 1, False) for t in range(2000, 7000, 1000)]
    assert calls == [(0, 1, True), (1000, 1, True),     # on time
                     *replayed, (7000, 1, True),        # 5 ms late: every tick, in order
                     (58_000, 51, True)]                # 50 ms late: once, 51 plant steps
    assert mcu.stats['late_wakeups'] == 2
    assert mcu.stats['unrun_ticks'] == 50               # the firmware ran none of those
