"""Load: 16 agents in lockstep for 10^5 agent-ticks, every message accounted for."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from etoc_agent.records.inspect import inspect_summary
from etoc_agent.records.reader import read_bag
from etoc_agent.runtime.contracts import LOCKSTEP_BATCH_TICKS
from etoc_plant_sim.generate import random_scenario_dict
from tests.support.deploy import launch

pytestmark = [pytest.mark.ros, pytest.mark.slow]

AGENTS = 16
TICKS = 6250  # 16 x 6250 = 10^5 agent-ticks


def test_soak_16_agents_every_message_accounted(tmp_path):
    scenario = tmp_path / "soak16.yaml"
    scenario.write_text(
        yaml.safe_dump(random_scenario_dict(AGENTS, seed=16, h=0.01, duration=TICKS * 0.01))
    )
    out = tmp_path / "soak"
    status, output = launch(
        scenario, out, "--agents-per-process", "4", "--agent-timeout", "30", timeout=900
    )
    assert status == 0, output
    rec = read_bag(out / "bag")
    summary = inspect_summary(rec)
    result = rec.result
    assert summary["ended_normally"] and result["ticks_completed"] == TICKS
    links = result["links"]
    assert len(links) >= AGENTS
    for link in links:
        assert link["received"] == link["sent"], link
        assert link["gaps"] == 0 and link["invalid"] == 0 and link["injected_drops"] == 0
    assert summary["invalid_messages"] == 0 and not result["gaps_seen_by_recorder"]
    # Every broadcast each sender made is in the bag, and each agent reported every tick.
    # The telemetry topic: READY (repeated each second until tick 0: a slow start on a
    # loaded CI machine sent two), WAITING heartbeats while an agent waits over 0.25 s
    # for a neighbour (one came near the end of such a run), and one FINAL, last.
    reports = rec.per_agent("telemetry")  # READY, a report per tick (from batches), FINAL
    ticks = rec.tick_reports()
    for i in range(1, AGENTS + 1):
        assert [m.tick for m in ticks[i]] == [-1, *range(TICKS)]
        codes = [m.tick for m in reports[i] if m.tick < 0]
        assert codes[-1] == -2 and codes.count(-2) == 1 and set(codes) <= {-1, -2, -3}, codes
        assert summary["topics"][f"/etoc/agent_{i}/telemetry"] == len(codes)
        batches = summary["topics"][f"/etoc/agent_{i}/trajectory"]
        assert batches <= math.ceil(TICKS / LOCKSTEP_BATCH_TICKS) + 2  # one per 16 ticks
    rss = result["supervisor_rss_mib"]
    growth = rss["end"] - rss["running"]
    assert growth < 40, f"supervisor memory grew by {growth:.1f} MiB"
    figures = {
        "agents": AGENTS,
        "ticks": TICKS,
        "agent_ticks": AGENTS * TICKS,
        "messages": sum(summary["topics"].values()),
        "broadcasts": sum(a["comm_events"] for a in summary["agents"]),
        "links": len(links),
        "wall_seconds": result["wall_seconds"],
        "supervisor_rss_mib": rss,
    }
    print("soak:", json.dumps(figures))
