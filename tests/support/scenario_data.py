"""Scenario parameters the small test scenarios share (one copy, used by several tests)."""

SMALL_PARAMS = {
    "alpha": 1,
    "beta": 2,
    "c0": 0,
    "c1": 1,
    "gamma": 0.1,
    "c0_comm": 0,
    "c1_comm": 1,
    "gamma_comm": 0.1,
    "h": 0.01,
    "duration": 1.0,
    "modes": {"communication": "event", "control": "event"},
}
