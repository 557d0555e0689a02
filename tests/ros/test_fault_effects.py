"""What a fault does to the optimum, measured on real runs (README, "Faults", the table).

Every run is ``scripts/launch.sh tests/data/fast_consensus.yaml --duration 40
--agents-per-process 3`` in lockstep, with its own ROS_DOMAIN_ID, compared with the
fault-free run of the same scenario. The faults are injected where each agent takes in
its in-neighbours' messages (``runtime/inbox.py``), whichever way they came, and lockstep
equals the twin however the agents are placed (``test_deployment.py``): one process for
the three agents costs a third of the CPU of three.

- A lost broadcast moves ``sum_i v_i`` but not the optimum: ``z = y* 1`` is an equilibrium
  for every value of the sum. Losses cost broadcasts and time instead.
- A link that delivers nothing after t = 0 pins the network to the sender's held ``z(0)``.
- A constant delay keeps the optimum until it exceeds the delay margin (1.5-2 s here).
- ``c~0 > 0`` keeps the average exact but leaves a disagreement of a fraction of ``c~0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml

from etoc_agent.cli.report import fault_numbers, report
from etoc_agent.records.frames import RunData, read
from etoc_plant_sim.metrics import time_to_tolerance
from tests.support.deploy import FAST, launch

pytestmark = pytest.mark.ros

DURATION = 40.0
KEPT = 1e-4  # "the optimum is kept": max_i |y_i - y*| at 40 s (fault-free: 1.6e-6)
WINDOW = 10.0  # the last 10 s, for errors that never settle


@dataclass
class Effect:
    run: RunData
    error: float  # max_i |y_i - y*| at the end
    window_y: float  # max over agents and the last WINDOW s of |y_i - y*|
    window_z: float  # the same for z_i
    mean_z: float  # mean_i z_i at the end
    t_z: float | None  # the generator's time to reach and stay within 1e-3 of y* (worst agent)
    broadcasts: int
    sum_v: tuple[float, float]
    z0: dict[int, float]


def measure(out: Path, *options: str, scenario: Path = FAST) -> Effect:
    status, output = launch(
        scenario, out, "--duration", f"{DURATION:g}", "--agents-per-process", "3", *options
    )
    assert status == 0, output
    run = read(out / "bag")
    tr, y_star = run.trajectory, run.y_star
    first, last = tr[tr["tick"] == tr["tick"].min()], tr[tr["tick"] == tr["tick"].max()]
    window = tr[tr["t"] >= tr["t"].max() - WINDOW]
    t_z = []
    for i in run.agent_ids:
        rows = tr[tr["agent"] == i].sort_values("tick")
        t_z.append(time_to_tolerance(rows["t"], rows["z"], y_star, 1e-3))
    f = fault_numbers(run)
    return Effect(
        run=run,
        error=float((last["y"] - y_star).abs().max()),
        window_y=float((window["y"] - y_star).abs().max()),
        window_z=float((window["z"] - y_star).abs().max()),
        mean_z=float(last["z"].mean()),
        t_z=None if None in t_z else max(t_z),
        broadcasts=int((run.events["kind"] == "comm").sum()),
        sum_v=(f["sum_v_initial"], f["sum_v_final"]),
        z0={int(a): float(z) for a, z in zip(first["agent"], first["z"], strict=True)},
    )


@pytest.fixture(scope="module")
def fault_free(tmp_path_factory) -> Effect:
    effect = measure(tmp_path_factory.mktemp("fault_free") / "run")
    assert effect.error < KEPT and effect.t_z is not None
    assert abs(effect.sum_v[1] - effect.sum_v[0]) < 1e-9
    return effect


def test_half_the_broadcasts_lost_moves_sum_v_but_not_the_optimum(tmp_path, fault_free):
    # The case: 92 of 193 broadcasts lost, sum v 3.79 -> 4.74, error 6.9e-7.
    lossy = measure(tmp_path / "drop", "--fault", "drop:1->2:0.5:3")
    link = next(x for x in fault_numbers(lossy.run)["links"] if (x["from"], x["to"]) == (1, 2))
    assert 0.3 < link["injected_drops"] / link["sent"] < 0.7 and link["accounted"]
    assert abs(lossy.sum_v[1] - lossy.sum_v[0]) > 0.1  # conservation is broken ...
    assert lossy.error < KEPT  # ... and the optimum is kept
    assert lossy.broadcasts > fault_free.broadcasts  # at a cost: +10 % measured


def test_heavy_loss_costs_broadcasts_and_time_not_the_optimum(tmp_path, fault_free):
    lossy = measure(tmp_path / "drop", "--fault", "drop:1->2:0.9")
    assert abs(lossy.sum_v[1] - lossy.sum_v[0]) > 1.0
    assert lossy.error < KEPT
    assert lossy.broadcasts >= 1.5 * fault_free.broadcasts  # measured 2.1-2.4x over 3 seeds
    assert lossy.t_z is not None and lossy.t_z > fault_free.t_z  # +1.1 to +6 s measured


def test_a_link_that_delivers_nothing_pins_the_network_to_the_held_value(tmp_path):
    cut = measure(tmp_path / "cut", "--fault", "drop:1->2:1.0")
    held = cut.z0[1]  # agent 2 holds agent 1's t = 0 broadcast for the whole run
    assert abs(held - cut.run.y_star) > 1.0
    final = cut.run.trajectory[cut.run.trajectory["tick"] == cut.run.trajectory["tick"].max()]
    assert (final["y"] - held).abs().max() < KEPT
    assert cut.error == pytest.approx(abs(held - cut.run.y_star), abs=KEPT)
    f = fault_numbers(cut.run)
    assert f["held_links"] == [{"from": 1, "to": 2, "lost": f["injected_drops"], "z_held": held}]
    md = report(cut.run, tmp_path / "report").read_text()
    assert "agent 2 received no broadcast of agent 1 after t = 0" in md
    assert "not at y*" in md


def test_a_delay_within_the_margin_keeps_the_optimum_and_costs_broadcasts(tmp_path, fault_free):
    late = measure(tmp_path / "delay", "--fault", "delay:1->2:50")  # 0.5 s
    assert late.error < KEPT
    assert abs(late.sum_v[1] - late.sum_v[0]) > 0.1
    assert late.broadcasts >= 2 * fault_free.broadcasts  # 3.2x measured


def test_a_delay_beyond_the_margin_loses_the_optimum(tmp_path):
    late = measure(tmp_path / "delay", "--fault", "delay:1->2:200")  # 2 s
    tr = late.run.trajectory
    early = (tr[(tr["t"] >= 10) & (tr["t"] < 20)]["z"] - late.run.y_star).abs().max()
    assert late.window_z > early > 0.1  # the oscillation grows: unstable, not slow


def _with_c0_comm(path: Path, c0_comm: float) -> Path:
    data = yaml.safe_load(FAST.read_text())
    data["params"].update(c0_comm=c0_comm, c0=c0_comm)  # Theorem 1: c0 >= c~0
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_c0_comm_leaves_a_disagreement_proportional_to_it(tmp_path, fault_free):
    found = {}
    for c in (1e-3, 1e-2):
        scenario = _with_c0_comm(tmp_path / f"c0_{c:g}.yaml", c)
        found[c] = effect = measure(tmp_path / f"run_{c:g}", scenario=scenario)
        # Every receiver holds the same values: sum v is conserved, and with these equal
        # curvatures d/dt (mean z - y*) = -2 alpha (mean z - y*): the average is exact.
        assert abs(effect.sum_v[1] - effect.sum_v[0]) < 1e-9
        assert abs(effect.mean_z - effect.run.y_star) < 1e-9
        # What stays is disagreement, a fraction of c~0 (measured 0.5 c~0 in z, 0.4-0.7 in y).
        assert 0.1 * c < effect.window_z < c
        assert 0.1 * c < effect.window_y < c
        assert effect.broadcasts < fault_free.broadcasts  # c~0 saves broadcasts
    assert 3 < found[1e-2].window_z / found[1e-3].window_z < 30
