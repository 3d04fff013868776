# The frsba pipeline: the simulated rig split into processes that exchange fixed-size samples
# over iceoryx2 (see ARCHITECTURE.md, "the pipeline").
#
# Run it with process-compose (`process-compose up`) or, where that is not installed, with
# `frsba up`, which reads this same file (crate frsba-launch). The file must validate against
# process-compose's schema (test `pipeline_file_validates_against_the_upstream_schema`), and
# `frsba up` rejects keys the schema does not know, with their line.
#
# No shell: every process is an `entrypoint`, [program, fixed arguments…] (none here), which
# both tools run as it is: no value is split into words, expanded or quoted. (Not `executable`
# and `args`: process-compose fills those in itself from `command` or `entrypoint`.)
#
# Substitution: `${NAME:-default}` only in the programs' paths (FRSBA_BIN_DIR) and in the
# sinks' default run directory. process-compose substitutes from its environment, in the text
# of the file before it parses it (a `"` or `\` in a value would break the YAML string);
# `frsba up` substitutes after parsing, from the values it passes (FRSBA_BIN_DIR: its own binary
# directory), so a value with spaces or quotes stays one argv element.
#
# Run-specific values reach the programs through environment variables that they read
# themselves (clap's `env` on each option; an option on the command line wins). Unset, the
# program's default applies:
#   every process (`frsba_pipeline::ServiceArgs`):
#     FRSBA_CONFIG          --config DIR    configuration directory (default: config)
#     FRSBA_PLANT           --plant FILE    plant file replacing <config>/plant.toml
#     FRSBA_RIG             --rig FILE      rig file (config/rigs/; default: the simulated rig)
#     FRSBA_DOMAIN          --domain NAME   iceoryx2 domain (resource prefix; default: frsba),
#                                           so several runs, such as parallel tests, do not
#                                           see each other's services
#     FRSBA_CPU             --cpu N         pin the process to one CPU (`frsba up`, lockstep:
#                                           the chain and ident, not the sinks)
#     FRSBA_FAULT           --fault FAULT   break the process on purpose (docs/faults.md)
#   recorder, viewer and ident:
#     FRSBA_OUT             --out DIR       run directory (the sinks' default:
#                                           runs/process-compose, their `environment` below)
#   viewer:
#     FRSBA_VIEWER_SPAWN    --spawn         true/false: spawn a Rerun viewer
#     FRSBA_VIEWER_CONNECT  --connect URL   also stream to a running Rerun viewer
#   controller:
#     FRSBA_CONTROLLER_EPISODES --episodes  all (default) or identification: leave tracking to
#                                           another controller. `frsba up --controller
#                                           python:MODULE` runs `python -m MODULE` (FRSBA_PYTHON,
#                                           else target/pyenv/bin/python) in this slot and a copy
#                                           of it, `controller-ident`, with identification
#     FRSBA_BIN_DIR                         (the Python one) the directory of the `frsba` tool,
#                                           for its trajectories (its --frsba PATH wins)
#   ident (the job):
#     FRSBA_CONTROLLER      --controller    arc, smc or pid (default: arc)
#     FRSBA_TRAJECTORY      --trajectory    default: T3
#     FRSBA_DURATION_S      --duration-s S  default: the trajectory's own
#     FRSBA_SEED            --seed N        default: study.toml's first_seed
#     FRSBA_JSON            --json FILE     the run JSON
#     FRSBA_CLOCK           --clock         lockstep (default) or realtime
#     FRSBA_MODEL           --model FILE    control with this model file (no identification)
#     FRSBA_PROGRESS        --progress      true/false (1/0, yes/no, on/off)
# process-compose passes its environment on: `FRSBA_TRAJECTORY=T1 process-compose up`.
# `frsba up` sets each of them, per process, from its own typed arguments and removes the rest,
# so a variable exported in the shell that started it does not reach its run.
#
# Readiness: every service prints a line `ready` on stdout once its iceoryx2 ports exist; a
# service that depends on another starts only after that line (`process_log_ready`), so no
# subscriber waits on a publisher that is not there yet. Start order (dependencies first, ties
# by name): plant-sim, recorder, sensor, valve-driver, controller, viewer, ident; shutdown goes
# in reverse. The recorder and the viewer start before the chain runs anything and ident waits
# for both, so they hold every sample from the first episode on.
#
# Shutdown: SIGTERM (15) to each process group, SIGKILL after 5 s.
version: "0.5"

processes:
  # Every topic into <out>/recording.mcap (MCAP, ros2msg + CDR). A sink: it polls, nobody waits
  # for its wake-up. Restarted at once after a failure (no backoff: what it misses while down is
  # the gap), at most 5 times in a run: a new recorder starts the next segment
  # (recording.1.mcap, …) and `frsba up` reports the gap between them.
  recorder:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-recorder"]
    environment:
      - "FRSBA_OUT=${FRSBA_OUT:-runs/process-compose}"
    ready_log_line: "ready"
    availability:
      restart: on_failure
      backoff_seconds: 0
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 10

  # The Rerun sink: every topic to <out>/viewer.rrd (and to a live viewer with
  # FRSBA_VIEWER_SPAWN=true or FRSBA_VIEWER_CONNECT=URL). A sink like the recorder; restarted at once
  # after a failure, at most 5 times, into the next file (viewer.1.rrd, …). In real time it
  # drops and counts rather than slow the loop.
  viewer:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-viewer"]
    environment:
      - "FRSBA_OUT=${FRSBA_OUT:-runs/process-compose}"
    ready_log_line: "ready"
    availability:
      restart: on_failure
      backoff_seconds: 0
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 20

  # The simulated hardware: truth model, valves with their delays, sensor models. It owns the
  # simulation clock; without it nothing can run, so a failure ends the run.
  plant-sim:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-plant-sim"]
    ready_log_line: "ready"
    availability:
      restart: exit_on_failure
    shutdown:
      signal: 15
      timeout_seconds: 5

  # Acquisition: raw counts -> calibrated angle, pressures and rate estimate. It holds nothing
  # but its filters, which a restart rebuilds from the current sample: restarted after a
  # failing exit, 1 s apart, at most 5 times in a run (meanwhile the valve driver has no fresh
  # pressure and the controller no measurement: both valves closed).
  sensor:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-sensor"]
    ready_log_line: "ready"
    depends_on:
      plant-sim:
        condition: process_log_ready
    availability:
      restart: on_failure
      backoff_seconds: 1
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 5

  # 60 Hz PWM and valve safety. Restarted after a failing exit, without limit (restart:
  # on_failure, max_restarts 0), 1 s apart (the default backoff).
  valve-driver:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-valve-driver"]
    ready_log_line: "ready"
    depends_on:
      plant-sim:
        condition: process_log_ready
    availability:
      restart: on_failure
    shutdown:
      signal: 15
      timeout_seconds: 5

  # ARC / SMC / PID. Restarted after a failing exit, 1 s apart, at most 5 times in a run; after
  # that it stays down and the run goes on until ident ends or Ctrl-C.
  controller:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-controller"]
    ready_log_line: "ready"
    depends_on:
      sensor:
        condition: process_log_ready
      valve-driver:
        condition: process_log_ready
    availability:
      restart: on_failure
      backoff_seconds: 1
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 5

  # Identification and then tracking: it drives the experiment, and when it is done the run is
  # done (exit_on_end); its exit status is the run's.
  ident:
    entrypoint: ["${FRSBA_BIN_DIR:-target/release}/frsba-ident"]
    ready_log_line: "ready"
    depends_on:
      controller:
        condition: process_log_ready
      recorder:
        condition: process_log_ready
      viewer:
        condition: process_log_ready
    availability:
      restart: exit_on_failure
      exit_on_end: true
    shutdown:
      signal: 15
      timeout_seconds: 5
