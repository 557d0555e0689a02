"""``etoc tune``: the search, its determinism, Theorem 1 constraints, outputs, bad input."""

from __future__ import annotations

import json
import math
import os
import pty
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from etoc_agent.cli.main import main
from etoc_plant_sim.scenario import load_scenario, read_scenario_data
from etoc_plant_sim.tune import (
    CONTROL_WEIGHT,
    STEADY_FACTOR,
    STEADY_WEIGHT_S,
    TUNABLE,
    search_space,
    tune,
)
from tests.support.deploy import ROOT

FAST = ROOT / "tests" / "data" / "fast_consensus.yaml"
# fast_consensus settles to 0.1 at 4.0 s with its own parameters (measured); 6 s leaves room
SMALL = ["--tol", "0.1", "--horizon", "6"]


def _tune_json(capsys, *extra: str) -> dict:
    assert main(["tune", str(FAST), *SMALL, "--json", *extra]) == 0
    out, err = capsys.readouterr()
    assert err == ""  # no progress bar off a terminal
    return json.loads(out)


def test_json_shape_budget_and_never_worse_than_baseline(capsys):
    doc = _tune_json(capsys, "--budget", "12", "--seeds", "2")
    assert set(doc) >= {"scenario", "tol", "horizon", "evaluations", "baseline", "best"}
    for key in ("baseline", "best"):
        assert set(doc[key]) >= {"params", "broadcasts", "control_updates", "t_settle"}
    assert doc["evaluations"] == 12
    assert doc["baseline"]["settled_runs"] == 2  # the file's own parameters settle here
    assert doc["best"]["score"] <= doc["baseline"]["score"]
    assert doc["best"]["t_settle"] <= 6.0


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_same_seed_same_result_whatever_the_workers(capsys):
    a = _tune_json(capsys, "--budget", "30", "--seed", "3", "--workers", "1")
    b = _tune_json(capsys, "--budget", "30", "--seed", "3", "--workers", "2")
    c = _tune_json(capsys, "--budget", "30", "--seed", "4", "--workers", "2")
    assert a["best"] == b["best"]
    assert a["trials"] == b["trials"]  # every trial, in order: the batch shape is the search's
    # another seed, another search (both start at the file's own parameters)
    assert [t["params"] for t in a["trials"]] != [t["params"] for t in c["trials"]]


def test_free_keeps_the_others_fixed():
    sc = load_scenario(FAST).with_params(duration=6)
    space = search_space(sc, ("beta", "gamma_comm"))
    res = tune([sc], space, 0.1, budget=10, workers=1)
    for t in res.trials:
        for name in TUNABLE:
            if name not in ("beta", "gamma_comm"):
                assert t.params[name] == getattr(sc.params, name)
    assert len({t.params["beta"] for t in res.trials}) > 5


def test_theorem_trials_meet_theorem_1(root):
    sc = load_scenario(root / "scenarios" / "paper_example.yaml").with_params(duration=2)
    space = search_space(sc, TUNABLE, theorem=True)
    lam_p = max(a.gains.lambda_max_P for a in sc.agents)
    pts = [space.params(x) for x in (space.lower, space.upper, (space.lower + space.upper) / 2)]
    for p in pts:
        assert 0 < p["gamma_comm"] < 1.0  # no eta given: min(1, eta/2) with eta free
        assert 0 < p["gamma"] < min(1.0, 1 / (2 * lam_p), p["gamma_comm"])
    assert math.isclose(pts[1]["gamma"], 0.999 * min(1 / (2 * lam_p), pts[1]["gamma_comm"]))


def test_theorem_refuses_a_fixed_parameter_that_breaks_it(root, capsys):
    rc = main(
        [
            "tune",
            str(root / "scenarios" / "paper_example.yaml"),
            "--tol",
            "1e-3",
            "--horizon",
            "1",
            "--theorem",
            "--free",
            "alpha,beta,c1,c1_comm,gamma_comm",
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "params.gamma" in err and "Theorem 1" in err


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_theorem_output_names_lemma1_bounds(capsys):
    doc = _tune_json(capsys, "--budget", "6", "--theorem")
    assert doc["theorem"] is True
    assert all(line.startswith("Lemma 1") for line in doc["lemma1_broken"])


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_writes_a_scenario_that_loads_with_the_tuned_params(tmp_path, capsys):
    out = tmp_path / "tuned.yaml"
    doc = _tune_json(capsys, "--budget", "8", "--out", str(out), "--plot", str(tmp_path / "fig"))
    text = out.read_text()
    assert text.startswith("# Tuned by etoc tune")
    assert "--budget 8" in text.splitlines()[1]
    assert "Before (the source's params)" in text and "After" in text
    tuned = load_scenario(out)
    src = read_scenario_data(FAST)
    data = yaml.safe_load(text)
    assert data["agents"] == src["agents"] and data["graph"] == src["graph"]
    for name in TUNABLE:
        assert getattr(tuned.params, name) == pytest.approx(doc["best"]["params"][name])
    png = tmp_path / "fig" / "trials.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in out.parent.iterdir() if p.name.startswith(".")] == []


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--tol", "0", "--horizon", "5"], "--tol"),
        (["--tol", "-1", "--horizon", "5"], "--tol"),
        (["--tol", "1e-2", "--horizon", "0"], "--horizon"),
        (["--tol", "1e-2", "--horizon", "nan"], "--horizon"),
        (["--tol", "1e-2", "--horizon", "5", "--budget", "0"], "--budget"),
        (["--tol", "1e-2", "--horizon", "5", "--seeds", "0"], "--seeds"),
        (["--tol", "1e-2", "--horizon", "5", "--free", "alpha,delta"], "unknown parameter delta"),
        (["--tol", "1e-2"], "--horizon"),
        (["--tol", "1e-2", "--horizon", "5", "--time-limit", "0"], "--time-limit"),
        (["--tol", "1e-2", "--horizon", "5", "--max-control-ratio", "x"], "--max-control-ratio"),
        # never settles at any trial: 1e-9 within 0.3 s is out of reach for every parameter set
        (["--tol", "1e-9", "--horizon", "0.3", "--budget", "6"], "no trial settled"),
    ],
)
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, match):
    out = tmp_path / "o" / "tuned.yaml"
    rc = main(["tune", str(FAST), *args, "--out", str(out), "--plot", str(tmp_path / "p")])
    o, err = capsys.readouterr()
    assert rc == 2 and o == ""
    assert err.count("\n") == 1 and err.startswith("etoc") and "Traceback" not in err
    assert match in err
    assert not out.exists() and not (tmp_path / "p").exists()


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_progress_bar_only_on_a_terminal(tmp_path):
    cmd = [sys.executable, "-m", "etoc_agent.cli.main", "tune", str(FAST), *SMALL, "--budget", "6"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    plain = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert plain.returncode == 0 and plain.stderr == ""
    leader, follower = pty.openpty()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=follower, env=env)
    os.close(follower)
    seen = b""
    while True:
        try:
            chunk = os.read(leader, 4096)
        except OSError:  # the terminal closes when the process exits
            break
        if not chunk:
            break
        seen += chunk
    assert proc.wait(timeout=300) == 0
    os.close(leader)
    assert b"etoc tune" in seen and b"/6 [" in seen  # tqdm throttles, so not every count


def test_initial_conditions_are_the_own_then_fixed_draws():
    from etoc_agent.cli.tune_cmd import initial_conditions

    data = read_scenario_data(FAST)
    a = initial_conditions(data, str(FAST), 3, 6.0)
    b = initial_conditions(data, str(FAST), 3, 6.0)
    own = load_scenario(FAST)
    assert [x.z0 for x in a[0].agents] == [x.z0 for x in own.agents]
    assert [x.z0 for x in a[1].agents] == [x.z0 for x in b[1].agents]
    assert [x.z0 for x in a[1].agents] != [x.z0 for x in a[2].agents]
    assert all(sc.params.duration == 6.0 for sc in a)
    assert Path(a[0].source) == FAST


def _settled_counts(run_dir: Path, tol: float) -> tuple[int, int, float]:
    """Broadcasts, control updates and settling time, read from ``simulate --out`` CSVs."""
    import csv

    y_star = json.loads((run_dir / "summary.json").read_text())["y_star"]
    worst: dict[int, float] = {}
    t_of: dict[int, float] = {}
    with open(run_dir / "trajectory.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            k = int(row["tick"])
            worst[k] = max(worst.get(k, 0.0), abs(float(row["y"]) - y_star))
            t_of[k] = float(row["t"])
    ticks = sorted(worst)
    settle = None
    for k in reversed(ticks):  # walk back from the end while the error stays in the band
        if worst[k] > tol:
            break
        settle = k
    assert settle is not None
    bc = ctl = 0
    with open(run_dir / "events.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            if int(row["tick"]) <= settle:
                bc += row["kind"] == "comm"
                ctl += row["kind"] == "control"
    return bc, ctl, t_of[settle]


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_objective_matches_simulate_csvs(tmp_path, capsys):
    tuned = tmp_path / "tuned.yaml"
    doc = _tune_json(capsys, "--budget", "10", "--out", str(tuned))
    best = doc["best"]
    assert main(["simulate", str(tuned), "--duration", "6", "--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    bc, ctl, t = _settled_counts(tmp_path / "run", 0.1)
    assert (bc, ctl) == (best["broadcasts"], best["control_updates"])
    assert t == pytest.approx(best["t_settle"])
    assert best["objective_to_settle"] == pytest.approx(bc + CONTROL_WEIGHT * ctl)
    steady = best["steady_broadcasts_per_s"] + CONTROL_WEIGHT * best["steady_control_updates_per_s"]
    assert best["score"] == pytest.approx(bc + CONTROL_WEIGHT * ctl + STEADY_WEIGHT_S * steady)
    # run on to 5 x the fast evaluator's settling time, which is within a tick or two of this
    assert best["steady_horizon"] >= max(6.0, 0.98 * STEADY_FACTOR * best["t_settle"])
    # a trial that does not settle is infeasible and ranks after every one that does
    base = doc["baseline"]
    assert base["settled_runs"] == base["runs"] == 1 and base["score"] < 1e9


def test_infeasible_trials_rank_after_feasible_ones():
    from etoc_plant_sim.tune import INFEASIBLE, evaluate

    sc = load_scenario(FAST).with_params(duration=6)
    own = {n: getattr(sc.params, n) for n in TUNABLE}
    ok = evaluate([sc], own, 0.1)
    short = evaluate([sc], own, 1e-9)  # not settled by the horizon
    diverged = evaluate([sc], {**own, "beta": 1e4}, 0.1)  # beta lambda_N h >> 2: unstable
    assert ok.feasible and ok.score < INFEASIBLE
    for bad in (short, diverged):
        assert not bad.feasible and bad.settled_runs == 0 and bad.score >= INFEASIBLE
        assert bad.broadcasts is None and bad.t_settle is None
    assert not math.isfinite(diverged.final_error) or diverged.final_error > 1.0


def test_the_tuned_paper_example_meets_the_demo_promise(root):
    """What scripts/demo.sh runs: every agent within 1e-3 of y*, events <= 10 % of the ticks."""
    from etoc_plant_sim.twin import run_twin

    path = root / "scenarios" / "paper_example_tuned.yaml"
    header = path.read_text().splitlines()[1]
    assert header.lstrip("# ").startswith("etoc tune scenarios/paper_example.yaml ")
    assert "--seeds 5" in header and "--out scenarios/paper_example_tuned.yaml" in header
    assert "paper_example_tuned.yaml" in (root / "scripts" / "demo.sh").read_text()
    res = run_twin(load_scenario(path), sample_every=0, record_events=False)
    ticks = res.n_ticks + 1
    assert res.max_abs_error < 1e-3
    for i in res.agent_ids:
        assert res.comm_counts[i] <= 0.1 * ticks and res.control_counts[i] <= 0.1 * ticks


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_fast_evaluator_agrees_with_the_reference_twin():
    """Not bit-identical (RK4 for the z ODE), but close: counts within a few per cent."""
    from etoc_plant_sim.batch import run_batch
    from etoc_plant_sim.tune import _fast_trials, evaluate

    sc = load_scenario(ROOT / "scenarios" / "paper_example_tuned.yaml").with_params(duration=30)
    own = {n: getattr(sc.params, n) for n in (*TUNABLE, "c0", "c0_comm")}
    trials = [own, {**own, "beta": 2 * own["beta"]}, {**own, "c1_comm": own["c1_comm"] / 2}]
    fast = _fast_trials(run_batch([sc], trials, 1e-3, 3000), trials, 1, 1e-3)
    for params, f in zip(trials, fast, strict=True):
        ref = evaluate([sc], params, 1e-3)
        assert ref.feasible and f.feasible
        assert abs(f.broadcasts - ref.broadcasts) <= 0.05 * ref.broadcasts
        assert abs(f.t_settle - ref.t_settle) <= 1.0


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_time_limit_stops_the_search_early(capsys):
    doc = _tune_json(capsys, "--budget", "10000", "--time-limit", "3")
    assert doc["stopped_by_time"] and 0 < doc["evaluations"] < 10000
    assert doc["best"]["evaluator"] == "reference"


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_max_control_ratio_caps_the_control_updates(capsys):
    doc = _tune_json(capsys, "--budget", "24", "--max-control-ratio", "1")
    cap = doc["control_cap"]
    assert cap == doc["baseline"]["control_updates"]
    assert doc["best"]["control_updates"] <= cap


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_pareto_front_is_not_dominated_and_is_plotted(tmp_path, capsys):
    doc = _tune_json(capsys, "--budget", "24", "--pareto", "--plot", str(tmp_path))
    front = doc["pareto"]
    assert front and (tmp_path / "trials.png").stat().st_size > 0
    ok = [t for t in doc["trials"] if t["settled_runs"] == t["runs"]]
    for p in front:
        assert not any(
            t["broadcasts"] <= p["broadcasts"]
            and t["control_updates"] <= p["control_updates"]
            and (t["broadcasts"], t["control_updates"]) != (p["broadcasts"], p["control_updates"])
            for t in ok
        )


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_header_reports_unseen_initial_conditions(tmp_path, capsys):
    out = tmp_path / "t.yaml"
    assert main(["tune", str(FAST), *SMALL, "--budget", "12", "--out", str(out)]) == 0
    capsys.readouterr()
    head = out.read_text()
    assert "initial conditions the tuning never saw (seeds 20001..20005)" in head
    assert "Figures below are the reference twin's" in head


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_a_small_budget_improves_a_generated_scenario(tmp_path, capsys):
    """Fewer evaluations than one batch still move off the start: >= 25 % fewer broadcasts."""
    from etoc_plant_sim.generate import random_scenario_dict

    params = {"beta": 7.0, "c1": 1.0, "gamma": 0.3, "c1_comm": 0.5, "gamma_comm": 0.4}
    data = random_scenario_dict(5, seed=101, h=0.01, duration=40.0, orders=(1, 4), params=params)
    path = tmp_path / "generated.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    assert (
        main(["tune", str(path), "--tol", "1e-3", "--horizon", "40", "--budget", "20", "--json"])
        == 0
    )
    doc = json.loads(capsys.readouterr()[0])
    assert doc["baseline"]["settled_runs"] == 1
    assert doc["best"]["broadcasts"] <= 0.75 * doc["baseline"]["broadcasts"]


@pytest.mark.slow  # left out of the fast subset (README: Tests)
def test_the_winner_lasts_even_when_the_best_fast_trials_drift_out_later():
    """A long search here favours runs that settle by T = 6 s and leave the band by 20 s
    (measured: the best 12 all do); the fast evaluator then finds ones that last."""
    sc = load_scenario(FAST).with_params(duration=6)
    res = tune([sc], search_space(sc), 0.1, budget=840, workers=2)
    best = res.best
    assert best.feasible and best.evaluator == "reference"
    assert best.steady_horizon >= 0.98 * STEADY_FACTOR * best.t_settle
