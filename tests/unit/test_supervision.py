"""The supervisor's clock protocol without DDS: start, the lockstep clock and horizon,
faults named within the timeout, realtime clock checks, the end of a run."""

from __future__ import annotations

import itertools
from types import SimpleNamespace

import pytest

from etoc_agent.runtime.contracts import LOCKSTEP_LEAD_TICKS
from etoc_agent.runtime.lag import SKEW_JUDGED_AFTER
from etoc_agent.runtime.protocol import FINAL, READY, WAITING
from etoc_agent.runtime.supervision import ClockTo, RunClock, RunEnd, Running, SendTick

IDS = (1, 2, 3)


def _clock(mode: str = "lockstep", n_ticks: int = 200) -> RunClock:
    return RunClock(IDS, 0.01, n_ticks, mode, 2.0, 30.0, 1.0, started=0.0)


def _report(code: int, **fields) -> SimpleNamespace:
    base = dict(tick=code, latest_seq=1, waiting_for=[], link_from=[], link_received=[],
                link_gaps=[], link_invalid=[], link_injected=[])  # fmt: skip
    return SimpleNamespace(**{**base, **fields})


_KIND = {ClockTo: "clock", SendTick: "tick", Running: "running", RunEnd: "end"}


def _kinds(outs) -> list[str]:
    return [_KIND[type(o)] for o in outs]


def _started(mode: str = "lockstep", n_ticks: int = 200) -> RunClock:
    c = _clock(mode, n_ticks)
    for i in IDS:
        assert c.on_state(i, 1, 0.1, 100.0, True) == []
    outs = []
    for i in IDS:
        outs += c.on_report(i, _report(READY), 0.2, 100.0, True)
    assert _kinds(outs) == ["running", "tick"]
    return c


def test_the_run_starts_only_when_every_agent_is_ready_and_matched():
    c = _clock()
    for i in IDS:
        c.on_state(i, 1, 0.1, 100.0, True)
        assert c.on_report(i, _report(READY), 0.2, 100.0, i != 3 and False) == []
    assert c.tick == -1
    assert _kinds(c.on_watchdog(0.3, 100.0, True)) == ["running", "tick"]
    assert c.tick == 0 and c.horizon == LOCKSTEP_LEAD_TICKS - 1


def _batch(first: int, last: int, seq: int = 1) -> SimpleNamespace:
    """A lockstep trajectory batch of ticks first..last (the fields the clock reads)."""
    ticks = list(range(first, last + 1))
    return SimpleNamespace(tick=ticks, latest_seq=[seq] * len(ticks), clock_seen=ticks, clock_now=0)


def test_clock_follows_the_slowest_agent_and_the_horizon_moves_on():
    c = _started()
    assert c.horizon == LOCKSTEP_LEAD_TICKS - 1
    for first in range(0, 48, 16):
        for i in (1, 2):
            assert c.on_batch(i, _batch(first, first + 15), 1.0, 100.0) == []  # 3 is slowest
    clocks, grants = [], []
    for first in range(0, 48, 16):
        outs = c.on_batch(3, _batch(first, first + 15), 1.0, 100.0)
        clocks += [o.t for o in outs if isinstance(o, ClockTo)]
        grants += [(c.tick, c.horizon)] if "tick" in _kinds(outs) else []
    assert clocks == pytest.approx([0.16, 0.32, 0.48])  # the slowest agent's completed tick
    # Past half the lead (tick 32 > 63 - 32) the horizon moves on by the lead.
    assert grants == [(32, 32 + LOCKSTEP_LEAD_TICKS - 1)]


def test_a_batch_out_of_order_ends_the_run_naming_the_agent():
    c = _started()
    c.on_batch(2, _batch(0, 15), 1.0, 100.0)
    outs = c.on_batch(2, _batch(17, 20), 1.0, 100.0)
    assert outs[0] == RunEnd(1, "agent 2 reported ticks 17..20 after tick 15")


def test_the_run_ends_after_the_last_tick_and_every_final_report():
    c = _started(n_ticks=3)
    outs = []
    for i in IDS:
        outs += c.on_batch(i, _batch(0, 2), 1.0, 100.0)
    assert outs[-1] == SendTick(stop=True)  # the stop message
    assert c.on_report(1, _report(FINAL), 1.1, 100.0, True) == []
    assert c.on_report(2, _report(FINAL), 1.1, 100.0, True) == []
    assert c.on_report(3, _report(FINAL), 1.1, 100.0, True)[0] == RunEnd(0, "run completed")


def test_a_silent_agent_is_named_and_a_blocked_one_is_listed_as_blocked():
    c = _started()
    c.on_batch(1, _batch(0, 0), 1.0, 100.0)
    c.on_report(3, _report(WAITING, waiting_for=[2]), 2.0, 100.0, True)
    assert c.on_watchdog(2.1, 100.0, True) == []
    outs = c.on_watchdog(3.5, 100.0, True)  # agent 2 silent since 0.2 s (timeout 2 s)
    code, detail = outs[0].code, outs[0].detail
    assert code == 1 and detail.startswith("agent 2 stopped answering")
    assert "blocked waiting for them: agents [3]" in detail


def test_realtime_names_a_drifting_clock_and_stops_after_the_last_tick():
    c = _started("realtime", n_ticks=100)
    assert c.start_unix == pytest.approx(100.2)
    batch = SimpleNamespace(tick=[0, 1], latest_seq=[1, 1], clock_seen=[0.01, 0.02], clock_now=0.02)
    assert c.on_batch(1, batch, 1.0, 100.2 + 0.021) == []
    late = SimpleNamespace(tick=[0], latest_seq=[1], clock_seen=[0.01], clock_now=-2.97)
    assert c.on_batch(2, late, 1.0, 100.2 + 0.03) == []  # judged once all have reported
    assert c.on_batch(3, batch, 1.0, 100.2 + 0.021) == []
    late = SimpleNamespace(tick=[1], latest_seq=[1], clock_seen=[0.02], clock_now=-2.96)
    assert c.on_batch(2, late, 1.0, 100.2 + 0.04) == []  # two batches: not yet judged
    late = SimpleNamespace(tick=[2], latest_seq=[1], clock_seen=[0.03], clock_now=-2.95)
    outs = c.on_batch(2, late, 1.0, 100.2 + 0.05)  # the third (SKEW_JUDGED_AFTER)
    # +3 s less what agent 1's batch shows the supervisor's delivery delay to be (1 ms)
    assert outs[0].code == 1 and "agent 2's clock drifts: +2.999 s" in outs[0].detail
    # when, by the supervisor's clock (its once-a-second /clock update has not run yet)
    assert outs[0].detail.endswith("(t = 0.050 s)") and c.sim_now == 0.0, outs[0].detail
    # Once the last tick is due (100 ticks of 10 ms), a batch that comes late is no fault.
    c = _started("realtime", n_ticks=100)
    for i, stamp in ((1, 1.04), (3, 1.04), (2, -2.0)):
        batch = SimpleNamespace(tick=[0], latest_seq=[1], clock_seen=[0.01], clock_now=stamp)
        assert c.on_batch(i, batch, 1.0, c.start_unix + 1.05) == []

    c = _started("realtime", n_ticks=100)
    assert c.on_clock_timer(1.0, 100.2 + 0.5) == [ClockTo(pytest.approx(0.5))]
    ticks = list(range(100))
    seen = [(k + 1) * 0.01 for k in ticks]
    run = SimpleNamespace(tick=ticks, latest_seq=[4] * 100, clock_seen=seen, clock_now=1.0)
    for i in IDS:
        assert c.on_batch(i, run, 1.5, 100.2 + 1.0) == []  # the clock is not at the end yet
    outs = c.on_clock_timer(1.6, 100.2 + 1.001)
    assert _kinds(outs) == ["clock", "tick"] and outs[-1] == SendTick(stop=True)


def test_agents_not_ready_in_time_are_named():
    c = _clock()
    c.on_state(1, 1, 0.1, 100.0, True)
    c.on_report(1, _report(READY), 0.2, 100.0, True)
    outs = c.on_watchdog(31.0, 130.0, True)
    assert outs[0] == RunEnd(1, "agents [2, 3] not ready within the start-up timeout of 30 s")


def test_a_start_that_cannot_happen_names_the_first_broadcast_it_lacks():
    c = _clock()
    for i in IDS:
        c.on_state(i, 1, 0.1, 100.0, True)
    c.on_report(1, _report(READY), 0.2, 100.0, True)
    c.on_report(2, _report(READY), 0.2, 100.0, True)
    c.on_report(3, _report(WAITING, waiting_for=[2]), 1.2, 101.0, True)
    outs = c.on_watchdog(31.0, 130.0, True)
    assert outs[0] == RunEnd(
        1,
        "agents [3] not ready within the start-up timeout of 30 s; "
        "agent 3 has no first broadcast from [2]",
    )


def test_a_repeated_ready_starts_the_run_once():
    """Agents repeat READY until tick 0 (START_REPORT_S): one in flight when the run
    starts changes nothing."""
    c = _started()
    assert c.on_report(2, _report(READY), 1.2, 101.0, True) == []
    assert c.tick == 0


def test_realtime_repeats_the_tick_as_a_heartbeat_within_the_agents_patience():
    """The agents stop after 6 x agent_timeout without a tick message: in realtime the
    supervisor repeats it every agent_timeout / 2, and only in realtime."""
    c = _started("realtime", n_ticks=100_000)
    sent = []
    for t in range(3, 400):
        for a in c.agents.values():  # their batches keep coming
            a.last_heard = t / 10
        if "tick" in _kinds(c.on_watchdog(t / 10, 100.0, True)):
            sent.append(t / 10)
    assert sent[0] == pytest.approx(1.2)  # started at 0.2; agent_timeout 2 s
    assert len(sent) >= 36 and all(1.0 <= b - a <= 1.1 + 1e-9 for a, b in itertools.pairwise(sent))
    c = _started("lockstep")
    assert all("tick" not in _kinds(c.on_watchdog(t / 10, 100.0, True)) for t in range(3, 100))


def test_the_supervisors_own_backlog_is_not_an_agents_drift():
    """Every batch reaching the supervisor 1.8 s late (it was busy) is no drift; one agent
    1.8 s off while the others are on time is."""
    c = _started("realtime", n_ticks=1000)
    start = c.start_unix
    for i in IDS:
        first = SimpleNamespace(tick=[0], latest_seq=[1], clock_seen=[0.01], clock_now=0.01)
        assert c.on_batch(i, first, 2.0, start + 0.01 + 1.8) == []
    later = SimpleNamespace(tick=[1], latest_seq=[1], clock_seen=[0.02], clock_now=0.02)
    for i in IDS:  # caught up: the next batches come without delay
        assert c.on_batch(i, later, 3.0, start + 0.02 + 0.001) == []
    assert max(a.skew_estimator.estimate for a in c.agents.values()) == pytest.approx(0.001)
    c = _started("realtime", n_ticks=1000)
    for k in range(SKEW_JUDGED_AFTER):  # a drift lasts: named once it spans those batches
        for i in IDS:
            skewed = 1.8 if i == 3 else 0.0
            stamp = 0.01 * (k + 1)
            batch = SimpleNamespace(tick=[k], latest_seq=[1], clock_seen=[stamp], clock_now=stamp)
            outs = c.on_batch(i, batch, 2.0 + k, start + stamp + 0.002 + skewed)
        assert (outs != []) == (k == SKEW_JUDGED_AFTER - 1), (k, outs)
    assert outs[0].code == 1 and "agent 3's clock drifts: +1.800 s" in outs[0].detail


def test_one_agents_batches_delayed_while_a_backlog_grows_are_no_drift():
    """An N = 128 run that started overloaded (2026-12-25): agent 91's first batches came
    1.95, 1.79 and 0.93 s after their clock stamps, while the others' latest had come
    0.4-0.7 s after theirs (their next ones were 1.25-1.48 s late too). On the first, the
    run ended naming agent 91's clock +1.28 s adrift. These are the bag's figures."""
    c = _started("realtime", n_ticks=1000)
    start = c.start_unix
    # (agent, receipt - start, offset = receipt - clock stamp), in the order they came
    came = [(1, 0.86, 0.52), (2, 1.34, 0.48), (1, 1.82, 0.66), (3, 2.54, 1.95),
            (3, 3.12, 1.79), (2, 3.19, 1.48), (1, 3.27, 1.11), (3, 3.29, 0.93),
            (2, 3.32, 0.61), (3, 3.36, 0.33), (1, 3.40, 0.16)]  # fmt: skip
    for i, received, offset in came:
        stamp = received - offset  # each tick taken on time, up to the stamp
        ticks = list(range(c.agents[i].acked_tick + 1, round(stamp / 0.01)))
        seen = [(k + 1) * 0.01 for k in ticks]
        batch = SimpleNamespace(tick=ticks, latest_seq=[1] * len(ticks), clock_seen=seen,
                                clock_now=stamp)  # fmt: skip
        assert c.on_batch(i, batch, received, start + received) == [], (i, received)


def test_a_growing_backlog_is_no_drift_of_an_agent_whose_window_spans_less_time():
    """A starved CI host: every batch reached the supervisor later and later, and the
    respawned agent sent its batches more often than the others. Its minimum over its 30
    batches spanned less time than theirs, and against their minima it was named drifting
    by 2.4 s. Against the others' latest offsets it is not; nor is anybody."""
    c = _started("realtime", n_ticks=10_000)
    widest = 0.0  # how far agent 3's windowed minimum got above the others'
    for half in range(120):  # every half second of the run
        t = half / 2
        delay = 0.15 * max(0.0, t - 20)  # the supervisor's backlog, growing from t = 20
        for i in IDS:
            if (i != 3 or t < 20) and half % 2:
                continue  # one batch a second; agent 3 one every half second from t = 20
            ticks = list(range(c.agents[i].acked_tick + 1, round(100 * (t + 0.5))))
            seen = [(k + 1) * 0.01 for k in ticks]
            batch = SimpleNamespace(tick=ticks, latest_seq=[1] * len(ticks), clock_seen=seen,
                                    clock_now=seen[-1])  # fmt: skip
            outs = c.on_batch(i, batch, t, c.start_unix + seen[-1] + delay)
            assert outs == [] or outs[0].code == 0, (t, i, outs)
        minima = sorted(a.skew_estimator.estimate for a in c.agents.values())
        widest = max(widest, c.agents[3].skew_estimator.estimate - minima[1])
    assert widest > 2.0  # the windows did disagree: against them, agent 3 drifted


def test_agents_that_fall_silent_before_the_start_are_named_before_the_timeout():
    """Agents report every START_REPORT_S until tick 0 and give up after AGENT_PATIENCE x
    agent_timeout without one; a supervisor that waited out its longer start-up timeout
    for them hung a run across namespaces for 90 s, unnamed."""
    c = _clock()  # agent_timeout 2 s: agents give up after 12 s; start-up timeout 30 s
    for i in IDS:
        c.on_state(i, 1, 0.1, 100.0, True)
    c.on_report(1, _report(READY), 0.2, 100.0, True)
    c.on_report(2, _report(READY), 0.2, 100.0, True)
    for t in range(1, 12):  # agents 2 and 3 keep reporting; agent 1 is silent
        c.on_report(3, _report(WAITING, waiting_for=[2]), t + 0.1, 100.0 + t, True)
        c.on_report(2, _report(READY), t + 0.1, 100.0 + t, True)
        assert c.on_watchdog(t + 0.15, 100.0 + t, True) == []
    outs = c.on_watchdog(12.3, 112.3, True)  # agent 1: silent for 12.1 s
    assert outs == [
        RunEnd(
            1,
            "agents [1] stopped answering during start-up: no report for 12.0 s; "
            "agent 3 has no first broadcast from [2]",
        )
    ]


def test_once_launch_sh_saw_a_process_die_a_silent_agent_is_named_after_agent_timeout():
    """A CI run lost two agent processes at start-up and the supervisor waited 6 x
    agent_timeout (180 s) before it named them. launch.sh's SIGUSR1 says a process died
    for good: its agents, silent or never heard, are named after agent_timeout."""
    c = _clock()  # agent_timeout 2 s
    c.on_report(1, _report(WAITING, waiting_for=[2]), 0.2, 100.0, True)
    for t in range(1, 4):  # agent 1 keeps reporting; 2 never did; 3 went silent at 0.3
        c.on_report(3, _report(READY), 0.3, 100.0, True) if t == 1 else None
        c.on_report(1, _report(WAITING, waiting_for=[2]), t + 0.1, 100.0 + t, True)
        assert c.on_watchdog(t + 0.15, 100.0 + t, True) == []  # 6 x 2 s: not yet
    c.died = {2, 3}  # their process died; agent 1's lives, waiting for agent 2
    outs = c.on_watchdog(3.2, 103.2, True)
    assert len(outs) == 1 and outs[0].code == 1
    assert outs[0].detail.startswith(
        "agents [2, 3] stopped answering during start-up: no report for 2.0 s "
        "(launch.sh saw their process die; its log says how)"
    )


def test_an_agent_whose_first_batch_comes_after_an_overload_fault_is_named_in_its_process():
    """test_overload named "agents 2-4 (process 1)" in 1 of 2 runs: agent 1's first batch
    came after the run had ended on its process-mates' lag, and a batch after the end was
    not looked at."""
    c = _started("realtime", n_ticks=1000)
    behind = [(k + 1) * 0.01 + 30.0 for k in range(3)]  # 30 s behind: beyond the tolerance
    for i in (2, 3):
        batch = SimpleNamespace(
            tick=[0, 1, 2], latest_seq=[1] * 3, clock_seen=behind, clock_now=behind[-1],
            process_id=77, process_cpu_s=1.0 + i,
        )  # fmt: skip
        c.on_batch(i, batch, 1.0, 100.2 + 0.03)
    assert c.ended
    late = SimpleNamespace(
        tick=[0, 1, 2], latest_seq=[1] * 3, clock_seen=behind, clock_now=behind[-1],
        process_id=77, process_cpu_s=4.0,
    )  # fmt: skip
    assert c.on_batch(1, late, 1.1, 100.2 + 0.04) == []
    (episode,) = c.overload.episodes()
    assert episode["agents"] == [1, 2, 3] and episode["pid"] == 77
    assert c.overload.sentence().startswith("overloaded: agents 1-3 (process 1) fell ")


def test_after_the_end_the_supervisor_waits_only_for_live_agents_without_final():
    c = _started(n_ticks=3)
    assert c.awaiting_final(1.0) == [1, 2, 3]
    c.on_report(2, _report(FINAL), 1.1, 100.0, True)
    c.on_batch(1, _batch(0, 2), 1.5, 100.0)  # heard at 1.5; agent 3 last at 0.2
    assert c.awaiting_final(1.6) == [1, 3]
    assert c.awaiting_final(0.2 + 2.0 + 0.01) == [1]  # 3 silent for agent_timeout: dead
    assert c.awaiting_final(1.5 + 2.0 + 0.01) == []
