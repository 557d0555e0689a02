"""Every document reference points into the project: no file cites the old design notes
(never shipped), and every section of ``docs/design.md`` cited by anchor has its heading."""

from __future__ import annotations

import re
import subprocess

from tests.support.deploy import ROOT

# README.md is being rewritten (issue 18); its references are the rewrite's to fix.
SKIP = {"README.md"}
CITE = re.compile(r"docs/design\.md#([a-z0-9-]+)")


def _tracked() -> dict[str, str]:
    names = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    out = {}
    for name in names:
        path = ROOT / name
        if name in SKIP or not path.is_file() or path.suffix in {".png", ".mcap", ".json"}:
            continue
        try:
            out[name] = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
    return out


def anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_anchor_is_githubs():
    assert anchor("The paper's example: errata") == "the-papers-example-errata"
    assert anchor("The environment: ROS 2 from wheels") == "the-environment-ros-2-from-wheels"


def test_no_file_cites_design_md():
    old = "DESIGN" + ".md"  # spelled so that this file does not cite it
    assert [name for name, text in _tracked().items() if old in text] == []


def test_every_cited_section_of_the_design_exists():
    design = (ROOT / "docs" / "design.md").read_text()
    sections = {anchor(m) for m in re.findall(r"^#+\s+(.*)$", design, flags=re.M)}
    cited = {(name, section) for name, text in _tracked().items() for section in CITE.findall(text)}
    assert cited, "nothing cites the design: the pattern is wrong"
    assert sorted((n, s) for n, s in cited if s not in sections) == []
