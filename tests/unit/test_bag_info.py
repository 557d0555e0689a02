"""metadata.yaml from the template is exactly what yaml.dump writes, as counts, times,
topics and the ending change."""

from __future__ import annotations

import yaml

from etoc_agent.records.model import _DUMPER, TopicCount, bag_info, render_bag_info

QOS = [{"history": "keep_last", "depth": 100, "reliability": "reliable"}]


def _info(counts: list[int], end_ns: int, custom: dict[str, str]) -> dict:
    topics = [
        TopicCount(f"/etoc/agent_{i}/state", "etoc_msgs/msg/StateBroadcast", QOS, "RIHS01_x", c)
        for i, c in enumerate(counts)
    ]
    return bag_info(
        "bag_0.mcap", topics, 1_700_000_000_000_000_000 if end_ns else 0, end_ns, custom
    )


def test_the_template_writes_what_yaml_dump_writes():
    cases = [
        ([0, 0], 0, {}),
        ([1, 5], 1_700_000_000_500_000_000, {"etoc.scenario": "a: b"}),
        ([2, 9], 1_700_000_001_000_000_000, {"etoc.scenario": "a: b"}),  # template reused
        ([2, 9, 4], 1_700_000_002_000_000_000, {"etoc.scenario": "a: b"}),  # a new topic
        ([3, 9, 4], 1_700_000_003_000_000_000, {"etoc.scenario": "a: b", "etoc.ended": "normal"}),
    ]
    for counts, end_ns, custom in cases:
        info = _info(counts, end_ns, custom)
        assert render_bag_info(info) == yaml.dump(info, Dumper=_DUMPER, sort_keys=False)
