"""The Rust PID's law in Python (``shared/control/src/pid.rs``): ``python -m frsba.examples.pid``.

One signed duty u drives both valves: u > 0 opens the charging valve with duty u, u < 0 the
exhaust valve with duty |u|, u = 0 closes both. Gains come from the tracking episode (the
orchestrator's relay-tuned, refined gains, in % of duty: kp %/deg, ki %/(deg·s), kd %·s/deg);
everything else from ``control.toml [pid]`` (``$FRSBA_CONFIG`` or ``--config``):

- derivative on measurement: D = −kd·θ̇f, θ̇f the sensor's rate through a first-order low-pass
  at ``derivative_lowpass_hz``, α = 1 − exp(−2π·fc·Ts), started at the first measured rate;
- dead-zone compensation u + c·sign(u), c = ``deadzone_compensation``, and a deadband: |u| ≤
  ``deadband`` is 0;
- the integral clamped to ±``integral_limit`` and not advanced on a sample where the output
  saturates at ±``output_limit`` with the error pushing further into it;
- a non-finite error or rate holds (both valves closed).

The operations are the Rust core's, in its order, so on the simulated rig (where a
measurement's time is k/200 s exactly) its commands equal the Rust PID's bit for bit.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..controller import Controller, ControllerError, Episode, Measurement, load_toml, main, number


class PidConfig:
    """``control.toml [pid]`` without the gains, validated as ``PidConfig::validate``."""

    def __init__(self, config_dir: Path):
        path = config_dir / "control.toml"
        doc = load_toml(path)
        f = lambda field, low, high: number(doc, path, f"pid.{field}", low, high)  # noqa: E731
        self.derivative_lowpass_hz = f("derivative_lowpass_hz", 0.0, math.inf)
        if self.derivative_lowpass_hz <= 0.0:
            raise ControllerError(
                f"{path}: pid.derivative_lowpass_hz = {self.derivative_lowpass_hz}: must be > 0"
            )
        self.deadzone_compensation = f("deadzone_compensation", 0.0, 1.0)
        self.deadband = f("deadband", 0.0, 1.0)
        self.integral_limit = f("integral_limit", 0.0, math.inf)
        self.output_limit = f("output_limit", 0.0, 1.0)
        if self.output_limit <= 0.0:
            raise ControllerError(f"{path}: pid.output_limit = {self.output_limit}: must be > 0")


class Pid(Controller):
    """The signed-duty PID with the episode's gains."""

    def __init__(self, args, config_dir: Path):
        self.cfg = PidConfig(config_dir)

    def start(self, episode: Episode):
        kp, ki, kd = episode.pid_gains
        for name, g in (("kp", kp), ("ki", ki), ("kd", kd)):
            if not (math.isfinite(g) and g >= 0.0):
                raise ControllerError(f"episode {episode.id}: pid_gains {name} = {g}: must be >= 0")
        self.kp, self.ki, self.kd = kp, ki, kd
        self.ts = 1.0 / episode.sample_hz
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * self.cfg.derivative_lowpass_hz * self.ts)
        self.integral = 0.0
        self.rate_filtered_dps = 0.0
        self.started = False

    def _compensate(self, u: float) -> float:
        if abs(u) <= self.cfg.deadband:
            return 0.0
        return u + self.cfg.deadzone_compensation * math.copysign(1.0, u)

    def signed_duty(self, m: Measurement) -> float:
        e = m.reference[0] - m.angle_deg
        if not (math.isfinite(e) and math.isfinite(m.rate_dps)):
            return 0.0
        if self.started:
            self.rate_filtered_dps += self.alpha * (m.rate_dps - self.rate_filtered_dps)
        else:
            self.rate_filtered_dps = m.rate_dps
            self.started = True
        c = self.cfg
        p = self.kp * e / 100.0
        d = -self.kd * self.rate_filtered_dps / 100.0
        integrated = min(
            max(self.integral + self.ki * e * self.ts / 100.0, -c.integral_limit),
            c.integral_limit,
        )
        u = self._compensate(p + integrated + d)
        if abs(u) > c.output_limit and u * e > 0.0:
            u = self._compensate(p + self.integral + d)
        else:
            self.integral = integrated
        return min(max(u, -c.output_limit), c.output_limit)

    def step(self, k: int, m: Measurement):
        u = self.signed_duty(m)
        if u > 0.0:
            return (min(u, 1.0), 0.0)
        if u < 0.0:
            return (0.0, min(-u, 1.0))
        return (0.0, 0.0)


if __name__ == "__main__":
    raise SystemExit(main(Pid, description="The Rust PID's law as a Python controller."))
