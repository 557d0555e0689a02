"""The runtime's contracts in one place: node names, exit codes, parameter defaults, timing.

``scripts/launch.sh`` passes a parameter only when the user gives the option, so the
defaults below are the only ones; ``python -m etoc_agent.runtime.contracts`` prints them for the
launcher's help text. Nothing here imports ROS.
"""

from __future__ import annotations

import sys

__all__ = [
    "AGENT_DEFAULTS",
    "AGENT_PATIENCE",
    "BATCH_SIM_S",
    "CLOCK_MODES",
    "EXIT_BAD_INPUT",
    "EXIT_FAULT",
    "EXIT_INTERRUPTED",
    "EXIT_OK",
    "EXIT_SUSPECT",
    "EXTERNAL_RTF",
    "FINAL_WAIT_S",
    "HEARTBEAT_S",
    "LOCKSTEP_BATCH_TICKS",
    "LOCKSTEP_EXTERNAL",
    "LOCKSTEP_LEAD_TICKS",
    "REALTIME_HEARTBEAT",
    "RESPAWN_GRACE_S",
    "RESPAWN_LIMIT",
    "RUN_DEFAULTS",
    "SETTLE_S",
    "START_REPORT_S",
    "STOP_LINGER_MAX_S",
    "STOP_LINGER_S",
    "SUPERVISOR_DEFAULTS",
    "SUPERVISOR_NODE",
    "agent_node_name",
]

SUPERVISOR_NODE = "etoc_supervisor"


def agent_node_name(agent_id: int) -> str:
    return f"etoc_agent_{agent_id}"


EXIT_OK = 0
EXIT_FAULT = 1  # the run ended on a detected fault (named in the bag and on stderr)
EXIT_BAD_INPUT = 2  # one line naming the file/parameter, no traceback
# The run completed, but it was not clean: messages were rejected (failed authentication)
# or dropped as invalid, a link is unaccounted, an unexpected publisher was seen, or an
# agent restarted without its checkpoint.
EXIT_SUSPECT = 3
EXIT_INTERRUPTED = 130

CLOCK_MODES = ("lockstep", "realtime")
# Why a lockstep run refuses external plants (exit 2): docs/design.md#external-plants.
LOCKSTEP_EXTERNAL = (
    "external plants need --clock realtime: a plant runs in wall time and cannot wait at "
    "the lockstep barrier, where agents run up to 64 ticks apart"
)
EXTERNAL_RTF = "external plants need --real-time-factor 1: a plant runs in wall time, not faster"

# Shared by the supervisor and every agent node (read-only ROS parameters).
RUN_DEFAULTS: dict[str, object] = {
    "clock_mode": "lockstep",
    # Seconds an agent may stay silent before the supervisor ends the run.
    "agent_timeout": 5.0,
    # Simulated seconds per wall second in realtime mode.
    "real_time_factor": 1.0,
    # Fault injection for experiments (etoc_agent/runtime/faults.py); "" = none.
    "fault": "",
    # Authenticated traffic (etoc_agent/runtime/keys.py): the keystore directory (a path,
    # never a key: parameters are published on /parameter_events) and the run's id, from
    # which every link key of the run is derived. "" = unauthenticated (benchmarks only).
    "keystore": "",
    "run_id": "",
    # Instead of the keystore: a 0600 file of this process's link keys for this run
    # (``etoc keys --links``; launch.sh writes one per process), so that the process does
    # no key agreement and never imports cryptography (docs/security.md).
    "link_keys": "",
    # Also record the lockstep acknowledgements (agent to agent, one per agent and tick;
    # every trajectory row holds the same tick and seq). Off: it costs the supervisor a
    # DDS delivery per agent and tick (bench/README.md). The agents know it too: they tag
    # their acknowledgements for the recorder only when it takes them.
    "record_acks": False,
}
SUPERVISOR_DEFAULTS: dict[str, object] = {
    "scenario_file": "",
    "bag_dir": "",
    # 0 keeps the scenario's own duration / event-check period.
    "duration": 0.0,
    "h": 0.0,
    "startup_timeout": 120.0,
    # Realtime: an agent whose clock differs from the supervisor's, or whose ticks lag
    # behind it, by more than this many wall seconds is named and ends the run.
    "clock_tolerance": 1.0,
    # A file the supervisor rewrites with one progress line (launch.sh, on a terminal).
    "progress_file": "",
    # Realtime, launch.sh --respawn: a silent agent may be restarting, so it is named
    # only after agent_timeout + RESPAWN_GRACE_S.
    "respawn": False,
    # launch.sh --external-plants: every agent's plant outside it, on etoc's default
    # topics (docs/scenario-format.md#external-plants); realtime only.
    "external_plants": False,
    # launch.sh: which agents share a process ("1,2,3,4;5,6,7,8"), so that an overload
    # names all of a process's agents, also those whose batches never came; "" = learn
    # it from the batches only.
    "agent_processes": "",
    # launch.sh --discovery-server auto: the pid of the server it started, watched (it
    # may die mid-run: ros/discovery.py); 0 = none of ours. The address is the process's
    # own ROS_DISCOVERY_SERVER.
    "discovery_server_pid": 0,
    # launch.sh: where it appends the agents of a process that died for good ("2,3", a
    # line each) before it sends SIGUSR1; "" = none (supervisor_loop.py).
    "died_file": "",
    # launch.sh --live PORT: the run served to Foxglove over its WebSocket protocol
    # (ros/live_view.py) on live_host:live_port (0 = off), at most live_rate messages a
    # second per channel.
    "live_port": 0,
    "live_host": "127.0.0.1",
    "live_rate": 20.0,
}
AGENT_DEFAULTS: dict[str, object] = {
    "agent_id": 0,
    # Realtime: the folder of the agents' checkpoints (launch.sh: the run's
    # checkpoints/), written with every batch and read by a respawned agent; "" = none.
    "checkpoint_dir": "",
    # 0 at the first start; launch.sh --respawn gives a restarted process one more.
    "incarnation": 0,
}

# A lockstep tick waiting this long for a neighbour sends a WAITING report.
HEARTBEAT_S = 0.25
# Before the supervisor's tick 0, an agent repeats READY (or says WAITING, naming the
# in-neighbours whose first broadcast is missing) this often: the start waits for no
# report that was lost, and a start that cannot happen is named.
START_REPORT_S = 1.0
# After the stop tick, how long to wait for neighbours' last broadcasts before FINAL.
FINAL_WAIT_S = 2.0
# A supervisor that ended the run stays at least STOP_LINGER_S for the stop tick to go
# out; after a fault, up to STOP_LINGER_MAX_S while agents heard within agent_timeout have
# not said FINAL. At N = 256, agents of starved processes missed a stop sent 0.3 s before
# the supervisor left, and waited out their whole patience (30 s) for a tick.
STOP_LINGER_S = 0.3
STOP_LINGER_MAX_S = FINAL_WAIT_S + 2.0
# At the end, how long an agent process waits for its readers to acknowledge its last
# messages (the FINAL report above all) before it leaves.
SETTLE_S = 2.0
# Lockstep: how many ticks the fastest agent may run ahead of the slowest one's completed
# tick. The supervisor grants it in steps of half (Tick.msg); it keeps every topic's
# backlog far inside the QoS history depth of 100, so the recorder loses nothing.
LOCKSTEP_LEAD_TICKS = 64
# Realtime: an agent publishes its trajectory batch every this many simulated seconds
# (and at least every agent_timeout / 4 wall seconds, so that a batch doubles as
# liveness).
BATCH_SIM_S = 1.0
# Lockstep: a batch every this many ticks. The batches are how the supervisor learns
# each agent's completed tick, so that it stays off the per-tick path (py-spy: receiving
# and recording every acknowledgement was a third of its time, and each agent's
# acknowledgement went to one more reader); 16 leaves the horizon's half-lead of 32
# ticks to spare.
LOCKSTEP_BATCH_TICKS = 16
# Realtime: the supervisor repeats its tick message (start time, current tick) every this
# fraction of agent_timeout in wall seconds; the agents take it as the supervisor's
# liveness (they stop after 6 x agent_timeout without any tick message). At the default
# agent_timeout of 5 s that is 0.4 messages per second, far inside the traffic budget.
REALTIME_HEARTBEAT = 0.5
# An agent gives up after this many agent_timeouts without a tick; a supervisor still
# starting names agents silent that long as gone.
AGENT_PATIENCE = 6
# launch.sh --respawn: restarts per agent process and run before its death is a fault,
# and how much longer than agent_timeout the supervisor waits for a restarting agent
# (a Python process with rclpy takes seconds to start on a busy host).
RESPAWN_LIMIT = 3
RESPAWN_GRACE_S = 30.0


def main() -> int:
    for name, value in {**RUN_DEFAULTS, **SUPERVISOR_DEFAULTS}.items():
        print(f"{name}={value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
