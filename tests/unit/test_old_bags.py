"""A bag recorded before the messages carried incarnation, mac_to and mac (and before the
/etoc/rejected channel) still reads: etoc inspect decodes it by the schemas it holds."""

from __future__ import annotations

import json

from etoc_agent.cli.main import main
from etoc_agent.records.reader import read_bag
from tests.support.deploy import ROOT

OLD = ROOT / "tests" / "data" / "bag_before_auth"  # launch.sh, paper example, 1 s, at ec20083


def test_inspect_reads_a_bag_from_before_authentication(capsys):
    assert main(["inspect", str(OLD), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["ended"] == "normal" and summary["authenticated"] is None
    assert summary["suspicions"] == [] and summary["rejected_messages"] == {}
    assert [a["id"] for a in summary["agents"]] == [1, 2, 3, 4]
    assert all(a["comm_events"] >= 1 for a in summary["agents"])
    assert main(["inspect", str(OLD)]) == 0
    assert "messages: recorded before authentication" in capsys.readouterr().out


def test_old_trajectory_rows_read_without_the_new_fields():
    rec = read_bag(OLD)
    reports = rec.tick_reports()
    assert all(len(rows) > 0 for rows in reports.values())
    assert not hasattr(rec.messages["/etoc/agent_1/state"][0], "mac")


def test_a_repeated_ready_is_one_tick_report():
    """An agent repeats READY until tick 0: a slow start records two; the tick reports
    hold one (a respawned agent's READY, of a new incarnation, stays)."""
    from types import SimpleNamespace as R

    from etoc_agent.records.reader import _one_ready

    reports = [R(tick=t, incarnation=n) for t, n in ((-1, 0), (-1, 0), (0, 0), (1, 0), (-1, 1))]
    reports.append(R(tick=-2, incarnation=1))  # FINAL: not a state
    assert [(m.tick, m.incarnation) for m in _one_ready(reports)] == [
        (-1, 0),
        (0, 0),
        (1, 0),
        (-1, 1),
    ]
