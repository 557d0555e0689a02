#!/usr/bin/env bash
# Start a distributed etoc run: the supervisor and one process per agent (or K agent
# nodes per process), each with its own log, on a ROS domain of its own; stop every
# child by pid on exit, error or Ctrl-C; exit with the supervisor's status.
#
#   scripts/launch.sh SCENARIO [--out DIR] [--clock lockstep|realtime] [--duration T]
#                     [--h H] [--domain-id N] [--agents-per-process K]
#                     [--real-time-factor F] [--agent-timeout S] [--startup-timeout S]
#                     [--clock-tolerance S] [--fault SPEC] [--record-acks] [--respawn]
#                     [--keys DIR] [--keys-for WHO=DIR]... [--run-id ID] [--no-auth]
#                     [--netns WHO=NAMESPACE]... [--external-plants] [--no-plant-standins]
#                     [--sensing-rate HZ] [--sensor-noise SD] [--sensor-latency S]
#                     [--discovery-server auto|HOST:PORT[;HOST:PORT...]]
#                     [--live PORT [--live-host ADDR] [--live-rate HZ]]
#
# Every message is authenticated (docs/security.md). --keys names a keystore made by
# `etoc keys`; without it, a fresh one is made in the run folder for this run only and
# removed when the run ends. --run-id (default: a fresh random id) must be the same on
# every host of one run. --keys-for gives WHO (supervisor, or agent ids) the keystore
# copy of its own host (as --netns does its namespace). --no-auth (benchmarks only) runs
# without tags or checks.
#
# --respawn (realtime only) restarts an agent process that dies, up to 3 times per process
# and run, as incarnation 1, 2, 3; it resumes from its checkpoint in OUT/checkpoints
# (docs/realtime.md). The pid file OUT/pids stays current.
# --netns starts the supervisor (WHO = supervisor) or agents (WHO = 1,2,...) inside an
# existing network namespace (as root), as stand-ins for separate hosts; DDS then runs over
# UDP only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4) with discovery range SUBNET unless set.
# --external-plants makes every agent's plant external, on etoc's default topics (a
# scenario may also say so per agent: docs/scenario-format.md#external-plants); realtime at
# a real-time factor of 1 only. For each agent process with an external plant, one
# etoc-plant process stands in for the hardware (--sensing-rate, default 100 Hz; noise and
# latency for experiments), unless --no-plant-standins says real drivers are there. A
# stand-in is hardware: --respawn does not restart it, and one that dies ends the run
# once its sensor is silent for the plant's sensor_timeout (exit 1). --netns pN=NAMESPACE
# starts the stand-in of agent N's plant in a namespace of its own.
# --discovery-server makes every node a client of a Fast DDS discovery server instead of
# multicast discovery (docs/deployment.md#a-discovery-server); the supervisor makes itself
# a super client, so it still sees every publisher. auto starts one here, on the
# supervisor's side (in its namespace under --netns), and stops it by pid at the end;
# HOST:PORT (;-separated for several, in ROS_DISCOVERY_SERVER's order) uses servers that
# are there already. A ROS_DISCOVERY_SERVER in the environment counts as HOST:PORT.
# --live PORT serves the run to Foxglove over its WebSocket protocol while it runs, from the
# supervisor (docs/deployment.md#a-live-view): on 127.0.0.1 unless --live-host names
# another address, at most --live-rate messages a second per channel (default 20).
# --fault injects a fault for an experiment (see README, "Faults"); it is announced and
# recorded in the bag, and never read from a scenario file.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
usage() { sed -n '6,14p' "$0" | sed 's/^# \{0,3\}//' >&2; exit 2; }
die() { echo "launch.sh: error: $*" >&2; exit 2; }

[ $# -ge 1 ] || usage
scenario="$1"; shift
[ -f "$scenario" ] || die "$scenario: no such scenario file"
# Defaults are the nodes' own (etoc_agent/runtime/contracts.py): an option not given is not passed.
out="" clock=lockstep domain="" per_process=1 fault="" keys="" run_id="" auth=1 respawn=0
external=scenario standins=1 rtf=1 discovery="${ROS_DISCOVERY_SERVER:-}"
run_params=() supervisor_params=() plant_params=()
declare -A netns_of=() keys_of=()
keys_for=()
while [ $# -gt 0 ]; do
  if [ "$1" = --record-acks ]; then run_params+=(-p "record_acks:=true"); shift; continue; fi
  if [ "$1" = --no-auth ]; then auth=0; shift; continue; fi
  if [ "$1" = --respawn ]; then respawn=1; supervisor_params+=(-p "respawn:=true"); shift; continue; fi
  if [ "$1" = --external-plants ]; then
    external=all; supervisor_params+=(-p "external_plants:=true"); shift; continue
  fi
  if [ "$1" = --no-plant-standins ]; then standins=0; shift; continue; fi
  [ $# -ge 2 ] || die "$1: needs a value"
  case "$1" in
    --out) out="$2" ;;
    --clock) clock="$2"; run_params+=(-p "clock_mode:=$2") ;;
    --duration) supervisor_params+=(-p "duration:=$2") ;;
    --h) supervisor_params+=(-p "h:=$2") ;;
    --domain-id) domain="$2" ;;
    --agents-per-process) per_process="$2" ;;
    --real-time-factor) rtf="$2"; run_params+=(-p "real_time_factor:=$2") ;;
    --sensing-rate)
      awk -v v="$2" 'BEGIN { exit !(v ~ /^[0-9.eE+-]+$/ && v + 0 > 0) }' || die "--sensing-rate: expected a number > 0, got $2"
      plant_params+=(-p "sensing_rate:=$2") ;;
    --sensor-noise | --sensor-latency)
      awk -v v="$2" 'BEGIN { exit !(v ~ /^[0-9.eE+-]+$/ && v + 0 >= 0) }' || die "$1: expected a number >= 0, got $2"
      plant_params+=(-p "$([ "$1" = --sensor-noise ] && echo noise || echo latency):=$2") ;;
    --agent-timeout) run_params+=(-p "agent_timeout:=$2") ;;
    --fault) fault="$2" ;;
    --keys) keys="$2" ;;
    --keys-for)
      [[ "$2" == *=* ]] || die "--keys-for: expected WHO=DIR, got $2"
      [ -d "${2#*=}" ] || die "--keys-for: ${2#*=}: no such directory"
      keys_for+=(--for "${2%%=*}=$(cd "${2#*=}" && pwd)")
      IFS=, read -r -a whos <<<"${2%%=*}"
      for who in "${whos[@]}"; do keys_of[$who]="$(cd "${2#*=}" && pwd)"; done
      ;;
    --run-id) run_id="$2" ;;
    --discovery-server) discovery="$2" ;;
    --live)
      [[ "$2" =~ ^[0-9]{1,5}$ ]] && [ "$2" -ge 1 ] && [ "$2" -le 65535 ] || die "--live: expected a TCP port 1..65535, got $2"
      supervisor_params+=(-p "live_port:=$2") ;;
    --live-host)
      [[ "$2" =~ ^[A-Za-z0-9.:-]+$ ]] || die "--live-host: expected an address or host name, got $2"
      supervisor_params+=(-p "live_host:=$2") ;;
    --live-rate)
      awk -v v="$2" 'BEGIN { exit !(v ~ /^[0-9.eE+-]+$/ && v + 0 > 0) }' || die "--live-rate: expected a number > 0, got $2"
      supervisor_params+=(-p "live_rate:=$2") ;;
    --startup-timeout) supervisor_params+=(-p "startup_timeout:=$2") ;;
    --clock-tolerance) supervisor_params+=(-p "clock_tolerance:=$2") ;;
    --netns)
      [[ "$2" == *=* ]] || die "--netns: expected WHO=NAMESPACE, got $2"
      IFS=, read -r -a whos <<<"${2%%=*}"
      for who in "${whos[@]}"; do netns_of[$who]="${2#*=}"; done
      ;;
    *) die "unknown option $1" ;;
  esac
  shift 2
done
case "$clock" in lockstep|realtime) ;; *) die "--clock: expected lockstep or realtime, got $clock" ;; esac
if [ -n "$domain" ]; then
  [[ "$domain" =~ ^[0-9]+$ ]] && [ "$domain" -le 232 ] || die "--domain-id: expected 0..232, got $domain"
  if [ "$domain" -gt 101 ]; then
    echo "launch.sh: WARNING: ROS_DOMAIN_ID=$domain: its DDS ports are in Linux's ephemeral range; 0..101 are safe" >&2
  fi
fi
if [ "$respawn" = 1 ] && [ "$clock" != realtime ]; then
  die "--respawn: needs --clock realtime (a lockstep run ends naming a dead agent; docs/realtime.md)"
fi
if [ -n "$discovery" ] && [ "$discovery" != auto ]; then
  # ROS_DISCOVERY_SERVER's syntax: servers by position (server id), empty positions allowed.
  IFS=';' read -r -a servers <<<"$discovery"
  named=0
  for server in ${servers[@]+"${servers[@]}"}; do
    [ -n "$server" ] || continue
    named=1
    if ! [[ "$server" =~ ^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?:([0-9]{1,5})$ ]] ||
      [ "${BASH_REMATCH[2]}" -lt 1025 ] || [ "${BASH_REMATCH[2]}" -gt 65535 ]; then
      die "--discovery-server: expected auto or HOST:PORT (PORT 1025..65535), got $server"
    fi
  done
  [ "$named" = 1 ] || die "--discovery-server: expected auto or HOST:PORT, got '$discovery'"
fi

if [ ${#netns_of[@]} -gt 0 ]; then
  [ "$per_process" = 1 ] || die "--netns: needs one agent per process (--agents-per-process 1)"
  # LOCALHOST (scripts/env.sh's default, so often inherited) never reaches another
  # namespace; keep it only when the caller gives static peers to reach them by.
  if [ "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" = LOCALHOST ] && [ -z "${ROS_STATIC_PEERS:-}" ]; then
    if [ -n "${ROS_AUTOMATIC_DISCOVERY_RANGE:-}" ]; then
      echo "launch.sh: --netns: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST cannot reach other namespaces; using SUBNET" >&2
    fi
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
  fi
  export FASTDDS_BUILTIN_TRANSPORTS="${FASTDDS_BUILTIN_TRANSPORTS:-UDPv4}"
  for ns in "${netns_of[@]}"; do
    ip netns exec "$ns" true 2>/dev/null || die "--netns: cannot enter network namespace $ns"
  done
fi
# shellcheck disable=SC1091
source "$root/scripts/env.sh"
scenario="$(cd "$(dirname "$scenario")" && pwd)/$(basename "$scenario")"

# The external plants' stand-in processes (one per agent process that has one); external
# plants with lockstep or another real-time factor are refused here (one line, exit 2).
plant_list=$(python -m etoc_agent.cli.launch_plan "$scenario" "$per_process" \
  plants "$external" "$clock" "$rtf") || exit 2
plant_groups=()
if [ "$standins" = 1 ] && [ -n "$plant_list" ]; then mapfile -t plant_groups <<<"$plant_list"; fi

if [ -z "$out" ]; then
  out="$root/runs/$(basename "$scenario" .yaml)-$(date +%Y%m%d-%H%M%S)-$$"
fi
[ -e "$out/bag" ] && die "--out: $out/bag exists already"
mkdir -p "$out/logs"
out="$(cd "$out" && pwd)"

# A domain id of our own: hold a lock on it for as long as the run lasts. Only 1..101:
# above that DDS's ports fall in Linux's ephemeral range (32768-60999), where any other
# socket of the host can hold one (ROS 2 docs, "About Domain ID").
exec {domain_lock}>/dev/null
if [ -z "$domain" ]; then
  for offset in $(seq 0 100); do
    candidate=$(( ( $$ + offset ) % 101 + 1 ))
    exec {domain_lock}>"/tmp/etoc-ros-domain-$candidate.lock"
    if flock -n "$domain_lock"; then domain=$candidate; break; fi
  done
  [ -n "$domain" ] || die "no free ROS_DOMAIN_ID in 1..101"
fi
export ROS_DOMAIN_ID="$domain"

params=("${run_params[@]}")
ephemeral_keys=""
if [ "$auth" = 1 ]; then
  if [ -z "$keys" ] && [ ${#keys_of[@]} -gt 0 ]; then
    keys="${keys_of[supervisor]:-${keys_of[$(printf '%s\n' "${!keys_of[@]}" | head -1)]}}"
  fi
  if [ -z "$keys" ]; then
    keys="$out/keys"
    etoc keys "$scenario" --out "$keys" >/dev/null || exit 2
    ephemeral_keys="$keys"
  fi
  [ -f "$keys/roster.json" ] || die "--keys: $keys/roster.json: no such file (make one with etoc keys)"
  # Every process of this launch runs on this host: check all their keys before starting any
  # (a keystore made just now for this run alone holds them: a short launch 4.30 -> 3.95 s).
  if [ -z "$ephemeral_keys" ] || [ ${#keys_for[@]} -gt 0 ]; then
    etoc keys "$scenario" --check "$keys" ${keys_for[@]+"${keys_for[@]}"} >/dev/null || exit 2
  fi
  keys="$(cd "$keys" && pwd)"
  [ -n "$run_id" ] || run_id=$(python -c 'import secrets; print(secrets.token_hex(16))')
  [[ "$run_id" =~ ^[A-Za-z0-9_-]+$ ]] || die "--run-id: letters, digits, _ and - only, got $run_id"
  params+=(-p "run_id:=$run_id")
fi
keystore_of() {  # the key parameter of WHO's process (none with --no-auth): the supervisor
  # reads its keystore; an agent or plant process only its link keys (etoc keys --links)
  [ "$auth" = 1 ] || return 0
  echo "-p"
  if [ "$1" = supervisor ]; then echo "keystore:=${keys_of[$1]:-$keys}"; else echo "link_keys:=$out/links/$1.links"; fi
}
agent_params=()
if [ "$clock" = realtime ]; then
  mkdir -p "$out/checkpoints"
  agent_params+=(-p "checkpoint_dir:=$out/checkpoints")
fi
if [ -n "$fault" ]; then
  [[ "$fault" != *"'"* ]] || die "--fault: no quotes allowed, got $fault"
  params+=(-p "fault:='$fault'")
  echo "launch.sh: WARNING: fault injection on for this run: $fault" >&2
fi
in_netns() {  # the command prefix that enters WHO's namespace, if it has one
  local ns="${netns_of[$1]:-}"
  if [ -n "$ns" ]; then echo "ip netns exec $ns"; fi
}
pids=()        # the supervisor, then one per agent process (the respawn loop's index)
plant_pids=()  # the plant stand-ins
children_alive() {
  local pid
  for pid in "${pids[@]}" "${plant_pids[@]}"; do
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null && return 0
  done
  return 1
}
stop_children() {  # [GRACE]: tenths of a second they get to leave on their own first
  local pid
  for _ in $(seq "${1:-0}"); do children_alive || break; sleep 0.1; done
  for pid in "${pids[@]}" "${plant_pids[@]}"; do [ -n "$pid" ] && kill -TERM "$pid" 2>/dev/null || true; done
  for _ in $(seq 50); do children_alive || break; sleep 0.1; done
  for pid in "${pids[@]}" "${plant_pids[@]}"; do [ -n "$pid" ] && kill -KILL "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}" "${plant_pids[@]}"; do [ -n "$pid" ] && wait "$pid" 2>/dev/null || true; done
  pids=() plant_pids=()
}
on_signal() {
  echo "launch.sh: $1: stopping the run" >&2
  # The supervisor first, so that it finishes the bag, then everyone else. One still
  # importing has SIGINT ignored (so a non-interactive shell starts a background child)
  # until it sets its handler, and would wait out its start-up timeout: TERM after 5 s.
  if [ -n "${supervisor:-}" ]; then
    kill -INT "$supervisor" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$supervisor" 2>/dev/null || break; sleep 0.1; done
    kill -TERM "$supervisor" 2>/dev/null || true
    wait "$supervisor" 2>/dev/null || true
  fi
  stop_children
  exit 130
}
finish() {  # on every exit: the children by pid, then this run's own keys
  # After a completed run (0, 3) every agent has sent FINAL and is leaving: each waits up
  # to SETTLE_S (2 s, contracts.py) for its last messages to be acknowledged. Give them
  # 3 s before TERM. After a fault or a signal they are stopped at once, as before.
  case "${status:-}" in 0 | 3) stop_children 30 ;; *) stop_children ;; esac
  stop_discovery_server
  rm -rf "$out/links"  # this run's link keys: secrets, of no use once it ends
  if [ -n "$ephemeral_keys" ]; then rm -rf "$ephemeral_keys"; fi
}
discovery_pid=""  # the server --discovery-server auto started
stop_discovery_server() {  # last: the nodes leaving still announce it
  [ -n "$discovery_pid" ] || return 0
  # What it cost (user + system: /proc/PID/stat fields 14 and 15), read while it runs and
  # logged once it has stopped (its own last lines would overwrite it before).
  local cpu=""
  cpu=$(awk -v hz="$(getconf CLK_TCK)" '{ sub(/^.*\) /, ""); printf "%.2f", ($12 + $13) / hz }' \
    "/proc/$discovery_pid/stat" 2>/dev/null || true)
  kill -TERM "$discovery_pid" 2>/dev/null || true
  for _ in $(seq 30); do kill -0 "$discovery_pid" 2>/dev/null || break; sleep 0.1; done
  kill -KILL "$discovery_pid" 2>/dev/null || true
  wait "$discovery_pid" 2>/dev/null || true
  [ -z "$cpu" ] || echo "launch.sh: discovery server CPU $cpu s" >>"$out/logs/discovery_server.log"
  discovery_pid=""
}
start_discovery_server() {  # --discovery-server auto: sets $discovery to its address
  local ns_address="" listen=127.0.0.1 port log="$out/logs/discovery_server.log"
  if [ -n "${netns_of[supervisor]:-}" ]; then
    ns_address=$(ip -n "${netns_of[supervisor]}" -4 -o addr show scope global | awk '{ sub("/.*", "", $4); print $4; exit }')
    [ -n "$ns_address" ] || die "--discovery-server auto: namespace ${netns_of[supervisor]} has no IPv4 address for the server"
    listen="$ns_address"
  elif [ "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" != LOCALHOST ]; then
    listen=0.0.0.0  # other hosts may be clients too: at this host's addresses, same port
  fi
  for _ in 1 2 3; do  # a port the kernel finds free (another run may take it first)
    port=$($(in_netns supervisor) python -c 'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("", 0)); print(s.getsockname()[1])')
    $(in_netns supervisor) "$root/scripts/bin/fast-discovery-server" -i 0 -l "$listen" -p "$port" >"$log" 2>&1 &
    discovery_pid=$!
    for _ in $(seq 100); do  # until it says it runs, or has exited (10 s at most)
      grep -q "Server is running" "$log" 2>/dev/null && break
      kill -0 "$discovery_pid" 2>/dev/null || break
      sleep 0.1
    done
    if grep -q "Server is running" "$log" 2>/dev/null && kill -0 "$discovery_pid" 2>/dev/null; then
      discovery="${ns_address:-127.0.0.1}:$port"
      echo "$discovery" >"$out/discovery_server"
      echo "$discovery_pid" >"$out/discovery_server.pid"
      return 0
    fi
    local why=""
    if kill -0 "$discovery_pid" 2>/dev/null; then
      kill -KILL "$discovery_pid" 2>/dev/null || true
      why="silent for 10 s"
    fi
    wait "$discovery_pid" 2>/dev/null && why="${why:-exited}" || why="${why:-status $?}"
    discovery_pid=""
    grep -q "allocate the specified listening port" "$log" || break
  done
  # Its own words: the line that says why (the server writes several), else its last one.
  local said
  said=$(sed 's/\x1b\[[0-9;]*m//g' "$log" | grep -v '^[[:space:]]*$' || true)
  said=$(grep -m1 "failed" <<<"$said" || grep -m1 -i -E "error while loading|cannot" <<<"$said" ||
    tail -1 <<<"$said")
  die "--discovery-server auto: the server did not start ($why): $said ($log)"
}
trap finish EXIT
trap 'on_signal SIGINT' INT
trap 'on_signal SIGTERM' TERM

# On a terminal, one updating progress line (the supervisor rewrites $out/progress).
progress=""
if [ -t 2 ]; then progress="$out/progress"; supervisor_params+=(-p "progress_file:=$progress"); fi
mapfile -t groups < <(python -m etoc_agent.cli.launch_plan "$scenario" "$per_process") || exit 2
# Which agents share a process: an overload then names all of them (runtime/overload.py).
agent_processes=$(IFS=';'; echo "${groups[*]}")
supervisor_params+=(-p "agent_processes:=$agent_processes")
if [ "$discovery" = auto ]; then start_discovery_server; fi
if [ -n "$discovery" ]; then
  # Every node a client of the server(s); the supervisor makes itself a super client.
  export ROS_DISCOVERY_SERVER="$discovery"
  # A server on another host is out of reach of localhost-only transports (env.sh's default).
  if [ "${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}" = LOCALHOST ] &&
    tr ';' '\n' <<<"$discovery" | grep -v '^$' | grep -qvE '^(127\.[0-9.]+|localhost):'; then
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
    echo "launch.sh: --discovery-server $discovery: not on this host, so discovery range SUBNET" >&2
  fi
  unset ROS_SUPER_CLIENT
  [ -z "$discovery_pid" ] || supervisor_params+=(-p "discovery_server_pid:=$discovery_pid")
  echo "launch.sh: discovery server ${discovery_pid:+(started here, pid $discovery_pid) }at $discovery" >&2
fi
mapfile -t own_keys < <(keystore_of supervisor)
# SIGUSR1 (an agent process died for good, below) kills a process that has no handler: the
# supervisor starts with it ignored, until it sets its own (supervisor_loop.py).
trap '' USR1
$(in_netns supervisor) etoc-supervisor --ros-args "${params[@]}" ${own_keys[@]+"${own_keys[@]}"} \
  "${supervisor_params[@]}" \
  -p "scenario_file:=$scenario" -p "bag_dir:=$out/bag" -p "died_file:=$out/died" \
  >"$out/logs/supervisor.log" 2>&1 &
supervisor=$!
trap - USR1
pids+=("$supervisor")
# The supervisor resolves the scenario (the slow part of start-up) while the agents start:
# grouping them (above) needs only their ids.
[ ${#groups[@]} -gt 0 ] || exit 2
if [ "$auth" = 1 ]; then  # the key agreement, here once: the agent processes only tag and check
  link_groups=()
  for group in "${groups[@]}" ${plant_groups[@]+"${plant_groups[@]}"}; do link_groups+=(--group "$group"); done
  etoc keys "$scenario" --links "$out/links" --keystore "$keys" --run-id "$run_id" \
    ${keys_for[@]+"${keys_for[@]}"} "${link_groups[@]}" >/dev/null || exit 2
fi
start_agents() {  # start_agents GROUP INCARNATION: one agent process; its pid in $!
  local extra=("${agent_params[@]}")
  [ "$2" -gt 0 ] && extra+=(-p "incarnation:=$2")
  local own_keys=()
  mapfile -t own_keys < <(keystore_of "${1%%,*}")
  local all=("${params[@]}" "${extra[@]}" ${own_keys[@]+"${own_keys[@]}"})
  $(in_netns "$1") etoc-agent --agent-ids "$1" ${all[@]+--ros-args "${all[@]}"} \
    >>"$out/logs/agent_${1//,/_}.log" 2>&1 &
}
for group in ${plant_groups[@]+"${plant_groups[@]}"}; do  # before their agents: x(0) is theirs
  mapfile -t own_keys < <(keystore_of "${group%%,*}")
  host="${group%%,*}"  # a stand-in runs beside its agent unless --netns pN=... says otherwise
  [ -z "${netns_of[p$host]:-}" ] || host="p$host"
  $(in_netns "$host") etoc-plant --agent-ids "$group" --ros-args "${params[@]}" \
    ${own_keys[@]+"${own_keys[@]}"} ${plant_params[@]+"${plant_params[@]}"} \
    >>"$out/logs/plant_${group//,/_}.log" 2>&1 &
  plant_pids+=("$!")
done
for group in "${groups[@]}"; do
  start_agents "$group" 0
  pids+=("$!")
done
echo "launch.sh: ${#groups[@]} agent processes${plant_groups[0]:+, ${#plant_groups[@]} plant stand-ins} and the supervisor on ROS_DOMAIN_ID=$domain ($clock); logs in $out/logs" >&2
if [ "$auth" = 1 ]; then
  echo "launch.sh: authenticated: keystore $keys${ephemeral_keys:+ (for this run only)}, run id $run_id" >&2
else
  echo "launch.sh: WARNING: --no-auth: messages are neither tagged nor checked" >&2
fi
write_pids() {  # the supervisor, the agent processes, then the plant stand-ins
  echo "$supervisor ${pids[*]:1} ${plant_pids[*]}" >"$out/pids.tmp" && mv "$out/pids.tmp" "$out/pids"
}
write_pids

ended_how() {  # ended_how STATUS: "status 139, SIGSEGV"
  if [ "$1" -gt 128 ]; then
    echo "status $1, SIG$(kill -l "$(($1 - 128))" 2>/dev/null || echo "$(($1 - 128))")"
  else
    echo "status $1"
  fi
}
declare -A restarts=()
agent_ended() {  # agent_ended INDEX STATUS: an agent process ended while the supervisor runs
  local idx=$1 code=$2 group="${groups[$(($1 - 1))]}" n why
  pids[idx]=""
  if [ "$code" != 0 ]; then
    n="${restarts[$idx]:-0}"
    if [ "$respawn" = 1 ] && [ "$n" -lt 3 ] && kill -0 "$supervisor" 2>/dev/null; then
      restarts[$idx]=$((n + 1))
      echo "launch.sh: agent process [$group] died ($(ended_how "$code")); restart $((n + 1)) of 3" >&2
      echo "launch.sh: restart $((n + 1)) (incarnation $((n + 1))) after status $code" \
        >>"$out/logs/agent_${group//,/_}.log"
      start_agents "$group" $((n + 1))
      pids[idx]=$!
      write_pids
    else
      why="no restart left"
      [ "$respawn" = 1 ] || why="not restarted (no --respawn)"
      echo "launch.sh: agent process [$group] died ($(ended_how "$code")); $why" >&2
      echo "launch.sh: died ($(ended_how "$code")); $why" >>"$out/logs/agent_${group//,/_}.log"
      echo "$group" >>"$out/died"
      # The supervisor names its silent agents after agent_timeout, not its longer waits
      # (the respawn grace; at start-up 6 x agent_timeout): supervisor_loop.py.
      kill -USR1 "$supervisor" 2>/dev/null || true
    fi
  fi
}

# Until the supervisor ends: an agent process that dies is named at once (and restarted
# with --respawn, at most 3 times each). A CI run lost two at start-up, and nothing said
# so until the supervisor gave up on them 180 s later.
status=0 supervisor_done=0
while kill -0 "$supervisor" 2>/dev/null; do
  if [ -n "$progress" ]; then
    # Display only (not synchronisation): redraw the line; look at the agents meanwhile.
    [ -f "$progress" ] && printf '\r\033[K%s' "$(cat "$progress" 2>/dev/null)" >&2
    sleep 0.5
    for idx in "${!pids[@]}"; do
      pid="${pids[$idx]}"
      [ "$idx" -gt 0 ] && [ -n "$pid" ] && ! kill -0 "$pid" 2>/dev/null || continue
      code=0
      wait "$pid" 2>/dev/null || code=$?
      agent_ended "$idx" "$code"
    done
    continue
  fi
  live=()
  for pid in "${pids[@]}"; do [ -n "$pid" ] && live+=("$pid"); done
  ended="" code=0
  wait -n -p ended "${live[@]}" 2>/dev/null || code=$?  # launch.sh names it, not bash
  [ -n "$ended" ] || continue
  if [ "$ended" = "$supervisor" ]; then status=$code; supervisor_done=1; break; fi
  for idx in "${!pids[@]}"; do
    [ "${pids[$idx]}" = "$ended" ] && agent_ended "$idx" "$code"
  done
done
if [ "$supervisor_done" = 0 ]; then
  [ -n "$progress" ] && [ -f "$progress" ] && printf '\r\033[K%s\n' "$(cat "$progress" 2>/dev/null)" >&2
  wait "$supervisor" || status=$?
fi
grep -h "etoc-supervisor: \(error\|warning\)" "$out/logs/supervisor.log" >&2 || true
if [ "$status" = 3 ]; then
  echo "launch.sh: WARNING: the run completed but is not clean (rejected or invalid messages, an unaccounted link, an unexpected publisher or an agent restarted without its checkpoint): etoc inspect $out/bag" >&2
fi
if [ "$status" -gt 128 ] && [ "$status" -ne 130 ]; then
  # Killed (SIGKILL, OOM, a crash): its bag has no summary. 130 is its own Ctrl-C exit.
  signal_name=$(kill -l "$(( status - 128 ))" 2>/dev/null || echo "signal $(( status - 128 ))")
  echo "launch.sh: error: the supervisor died (SIG$signal_name, status $status); stopping the agents" >&2
  stop_children
  if [ -e "$out/bag" ]; then
    echo "launch.sh: recovering the bag: etoc recover $out/bag" >&2
    etoc recover "$out/bag" >&2 || echo "launch.sh: error: etoc recover failed on $out/bag" >&2
  fi
fi
# An overload is named on the last line too (runtime/overload.py): a lost message or a
# lagging agent reads differently when the machine could not keep up.
overloaded=$(grep -ho "overloaded: .*" "$out/logs/supervisor.log" 2>/dev/null | tail -1 || true)
echo "launch.sh: bag: $out/bag${overloaded:+ ($overloaded)}"
exit "$status"
