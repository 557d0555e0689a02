"""Realtime: a process's agents take their due ticks together, as one stacked step.

The agents of one process fall due on the same ticks (one start time, one h). Each
agent's scalar ``AgentStep.advance`` cost 36 us of CPU right after the process's wake
(16 agents per process, N = 64, ``time.thread_time`` around the calls); the stack
(``etoc_plant_sim/stack.py``) runs the same formulas once per plant order for all of
them, bit for bit each agent's own step. Everything around the step (the inbox, the
events, the rows, the batches) is each agent's protocol's own, through the parts its
:meth:`~etoc_agent.runtime.protocol.AgentProtocol.on_clock` uses, so one agent alone
ticks exactly as before. An agent with an external plant takes its scalar step (its x
comes from its sensor); so do lanes too few on their tick for a stack to pay
(``STACK_MIN_LANES``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from time import perf_counter, thread_time

from etoc_agent.runtime.protocol import AgentProtocol, Publish
from etoc_plant_sim.stack import StepStack
from etoc_plant_sim.step import AgentStep

__all__ = ["STACKS_KEPT", "STACK_MIN_LANES", "WAKE_BUDGET_S", "ProcessClock"]

# Fewer lanes due on one tick take their scalar steps: numpy's cost per call does not
# shrink with the lanes, and a warm loop (bench/deployment.py ``stack_step_warm``, N = 128's
# scenario) put the stack at 33 / 16 / 9.9 / 6.8 us per lane for 4 / 8 / 16 / 32 lanes
# against 18 / 14 / 14 / 14 us for the scalar steps: the stack pays from about 10.
STACK_MIN_LANES = 12

STACKS_KEPT = 32  # sets of lanes whose stacks are kept (one, while every agent keeps time)
# A wake that has taken ticks for this long (wall seconds) leaves the rest to the next
# one: its batches go out and DDS is served in between. Four agents catching up in one
# wake at rtf 100 sent nothing for over 1 s, and the supervisor ended the run ("did not
# report the last tick"). A respawned agent's catch-up is not cut (``resuming``).
WAKE_BUDGET_S = 0.05


class ProcessClock:
    """The stacks of one process's agents, made once per set of lanes that tick together."""

    def __init__(self, min_lanes: int = STACK_MIN_LANES) -> None:
        self._stacks: dict[tuple[AgentStep, ...], StepStack] = {}
        self.min_lanes = max(2, min_lanes)  # fewer due on a tick: their scalar steps
        self._stack_seconds = 0.0  # CPU in the stacked steps since the last take

    def take_stack_seconds(self) -> float:
        """CPU seconds (this thread's) spent in stacked steps since the last call."""
        taken, self._stack_seconds = self._stack_seconds, 0.0
        return taken

    def _stack(self, steps: tuple[AgentStep, ...]) -> StepStack:
        stack = self._stacks.get(steps)
        if stack is None:
            if len(self._stacks) >= STACKS_KEPT:  # lanes that keep changing (a skewed clock)
                self._stacks.clear()
            stack = self._stacks[steps] = StepStack(steps)
        return stack

    def on_clock(
        self,
        protocols: Sequence[AgentProtocol],
        now: float,
        wall: float,
        wall_now: Callable[[], float] | None = None,
    ) -> list[list[Publish]]:
        """Every tick due by ``wall`` on each agent's own clock; what each publishes.

        ``wall_now``: the Unix time now. A wake ends after ``WAKE_BUDGET_S`` of it, and its
        batches are stamped (their ``clock_now``) when its ticks are done, as their
        process CPU is taken when they are sent. Stamped with ``wall``, a long catch-up's
        batches put its CPU into the time before it: 4.4 cores for one process in a
        test_overload run. None: no budget, stamped ``wall`` (each agent's ``on_clock``)."""
        outs: list[list[Publish]] = []
        active: list[int] = []
        for r, p in enumerate(protocols):
            begun = p.clock_begin(now, wall)
            outs.append(begun or [])
            if begun is not None:
                active.append(r)
        ticking = list(active)
        until = None if wall_now is None else wall_now() + WAKE_BUDGET_S
        while ticking:
            late = until is not None and wall_now is not None and wall_now() > until
            if late and not any(protocols[r].resuming for r in ticking):
                break
            by_tick: dict[int, list[tuple[int, dict, float]]] = {}
            alone: list[tuple[int, int, dict, float]] = []  # a sensed plant: its own step
            for r in ticking:
                due = protocols[r].due_tick(wall)
                if due is None:
                    continue
                k, values, clock = due
                if protocols[r].sensing is None:
                    by_tick.setdefault(k, []).append((r, values, clock))
                else:
                    alone.append((r, k, values, clock))
            for k, lanes in list(by_tick.items()):
                if len(lanes) < self.min_lanes:  # too few on the tick: scalar is cheaper
                    alone += [(r, k, values, clock) for r, values, clock in lanes]
                    del by_tick[k]
            ticking = []
            for r, k, values, clock in alone:
                p = protocols[r]
                outs[r] += p.advance(k, values, clock, wall)
                p.took_tick(k)
                if (k + 2) * p.h <= clock + 1e-9:  # due_tick's own test, with its clock
                    ticking.append(r)  # a catch-up: tick k + 1 is due by ``wall`` too
            for k, lanes in by_tick.items():
                steps = tuple(protocols[r].step for r, _, _ in lanes)
                began, cpu = perf_counter(), thread_time()
                stepped = self._stack(steps).advance(k, [values for _, values, _ in lanes])
                self._stack_seconds += thread_time() - cpu
                took = (perf_counter() - began) / len(lanes)  # the stack's share per lane
                for (r, _, clock), out in zip(lanes, stepped, strict=True):
                    p = protocols[r]
                    outs[r] += p.stepped(k, out, took, clock, wall)
                    p.took_tick(k)
                    if (k + 2) * p.h <= clock + 1e-9:
                        ticking.append(r)
        ended = wall if wall_now is None else max(wall, wall_now())
        for r in active:
            outs[r] += protocols[r].clock_end(ended)
        return outs
