"""The scenario format's JSON Schema, ``etoc schema``, ``etoc new`` and the documented example."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest
import yaml

from etoc_agent.cli.main import main
from etoc_plant_sim.convergence import events_to_tolerance
from etoc_plant_sim.errors import EtocError
from etoc_plant_sim.scenario import load_scenario, scenario_from_dict
from etoc_plant_sim.schema import SCENARIO_SCHEMA
from etoc_plant_sim.template import MAX_TEMPLATE_AGENTS, starter_scenario
from etoc_plant_sim.twin import run_twin, run_twin_vectorised
from tests.support.marks import fast_first

ROOT = Path(__file__).resolve().parents[2]
BAD = ROOT / "tests" / "bad_scenarios"
VALIDATOR = jsonschema.Draft202012Validator(SCENARIO_SCHEMA)
# The structural errors of the bad-input corpus: wrong types, missing fields, unknown keys,
# signs of single numbers, edge syntax, mode names. The rest are the reader's (sizes,
# convexity, connectivity, balance, transmission zeros, YAML-level refusals).
STRUCTURAL = [
    "agent_id_zero",
    "comments_only",
    "cost_not_string",
    "description_not_string",
    "duration_negative",
    "edge_bad_syntax",
    "empty",
    "h_zero",
    "initial_seed_negative",
    "missing_agents",
    "missing_param_h",
    "mode_invalid",
    "name_not_string",
    "negative_weight",
    "top_level_list",
    "unknown_agent_key",
    "unknown_key",
    "wrong_type_alpha",
]


def _valid(data) -> bool:
    return VALIDATOR.is_valid(data)


def test_the_schema_is_a_valid_draft_2020_12_schema():
    jsonschema.Draft202012Validator.check_schema(SCENARIO_SCHEMA)


def test_etoc_schema_prints_it(capsys):
    assert main(["schema"]) == 0
    assert json.loads(capsys.readouterr().out) == SCENARIO_SCHEMA


def _shipped() -> list[Path]:
    return [*sorted((ROOT / "scenarios").glob("*.yaml")), ROOT / "tests/data/fast_consensus.yaml"]


@pytest.mark.parametrize("path", _shipped(), ids=lambda p: p.name)
def test_every_shipped_scenario_validates(path):
    load_scenario(path)  # the reader accepts it ...
    errors = [e.message for e in VALIDATOR.iter_errors(yaml.safe_load(path.read_text()))]
    assert not errors  # ... and so does the schema


@pytest.mark.parametrize("name", STRUCTURAL)
def test_the_schema_rejects_the_structural_errors_of_the_bad_corpus(name):
    data = yaml.safe_load((BAD / f"{name}.yaml").read_text(encoding="utf-8"))
    assert not _valid(data)
    with pytest.raises(EtocError):
        load_scenario(BAD / f"{name}.yaml")


def test_every_bad_file_the_schema_accepts_is_one_the_reader_refuses_for_a_semantic_reason():
    for path in sorted(BAD.glob("*.yaml")):
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (yaml.YAMLError, ValueError):  # UnicodeDecodeError is a ValueError
            continue  # refused before any structure exists
        if _valid(data):
            assert path.stem not in STRUCTURAL
            with pytest.raises(EtocError):
                load_scenario(path)


@pytest.mark.parametrize("n", fast_first([3, 2, 5, 8, MAX_TEMPLATE_AGENTS]))
def test_etoc_new_writes_a_valid_scenario_that_settles_within_its_duration(n, tmp_path, capsys):
    out = tmp_path / "new.yaml"
    assert main(["new", str(n), "--out", str(out)]) == 0
    capsys.readouterr()
    text = out.read_text()
    assert text == starter_scenario(n) and text.count("#") >= 10  # commented
    assert _valid(yaml.safe_load(text))
    sc = load_scenario(out)
    assert len(sc.agents) == n
    res = run_twin_vectorised(sc)  # one non-quadratic agent: integrate_z, as the reference
    settled = events_to_tolerance(res, 1e-3)
    assert settled["tick"] is not None and settled["t"] < sc.params.duration


@pytest.mark.parametrize("arg", ["1", "17", "x", "-3"])
def test_etoc_new_bad_n_one_line_exit_2(arg, tmp_path, capsys):
    out = tmp_path / "n.yaml"
    assert main(["new", arg, "--out", str(out)]) == 2
    o, err = capsys.readouterr()
    assert o == "" and err.count("\n") == 1 and "N: expected an integer" in err
    assert not out.exists()


def test_etoc_new_never_overwrites(tmp_path, capsys):
    out = tmp_path / "n.yaml"
    out.write_text("mine")
    assert main(["new", "3", "--out", str(out)]) == 2
    assert out.read_text() == "mine"
    assert "exists" in capsys.readouterr().err


def test_the_minimal_example_of_the_format_doc_runs():
    doc = (ROOT / "docs" / "scenario-format.md").read_text()
    block = re.search(r"<!-- minimal -->\s*```yaml\n(.*?)```", doc, re.S)
    assert block is not None
    data = yaml.safe_load(block.group(1))
    assert _valid(data)
    sc = scenario_from_dict(data, "docs/scenario-format.md")
    res = run_twin(sc, sample_every=1)
    assert events_to_tolerance(res, 1e-3)["tick"] is not None
