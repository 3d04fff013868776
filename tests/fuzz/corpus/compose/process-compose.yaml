# The frsba pipeline: the simulated rig split into processes that exchange fixed-size samples
# over iceoryx2 (see ARCHITECTURE.md, "the pipeline").
#
# Run it with process-compose (`process-compose up`) or, where that is not installed, with
# `frsba up`, which reads this same file (crate frsba-launch). The file must validate against
# process-compose's schema (test `pipeline_file_validates_against_the_upstream_schema`), and
# `frsba up` rejects keys the schema does not know, with their line.
#
# Variables: `${NAME:-default}` is filled in by both tools. process-compose takes the values
# from the environment; `frsba up` from the values it passes (FRSBA_BIN_DIR, FRSBA_CONFIG,
# FRSBA_DOMAIN, FRSBA_SERVICE_ARGS — e.g. `--cpu 1` to pin every process of the lockstep
# chain to one CPU —, FRSBA_OUT, the run directory the recorder and the viewer write to,
# FRSBA_VIEWER_ARGS (`--spawn`, `--connect [URL]`), FRSBA_SINK_ARGS (`--plant FILE`) and
# FRSBA_JOB_ARGS, the ident job's `--controller … --trajectory …`);
# without a value the default after `:-` applies. FRSBA_DOMAIN is the iceoryx2 domain (prefix), so several runs, such
# as parallel tests, do not see each other's services.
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
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-recorder --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} --out ${FRSBA_OUT:-runs/process-compose} ${FRSBA_SINK_ARGS:-}"
    ready_log_line: "ready"
    availability:
      restart: on_failure
      backoff_seconds: 0
      max_restarts: 5
    shutdown:
      signal: 15
      timeout_seconds: 10

  # The Rerun sink: every topic to <out>/viewer.rrd (and to a live viewer with
  # FRSBA_VIEWER_ARGS=--spawn or --connect [URL]). A sink like the recorder; restarted at once
  # after a failure, at most 5 times, into the next file (viewer.1.rrd, …). In real time it
  # drops and counts rather than slow the loop.
  viewer:
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-viewer --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} --out ${FRSBA_OUT:-runs/process-compose} ${FRSBA_VIEWER_ARGS:-} ${FRSBA_SINK_ARGS:-}"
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
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-plant-sim --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} ${FRSBA_SERVICE_ARGS:-}"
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
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-sensor --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} ${FRSBA_SERVICE_ARGS:-}"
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
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-valve-driver --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} ${FRSBA_SERVICE_ARGS:-}"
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
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-controller --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} ${FRSBA_SERVICE_ARGS:-}"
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
    command: "${FRSBA_BIN_DIR:-target/release}/frsba-ident --config ${FRSBA_CONFIG:-config} --domain ${FRSBA_DOMAIN:-frsba} ${FRSBA_SERVICE_ARGS:-} ${FRSBA_JOB_ARGS:-}"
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
