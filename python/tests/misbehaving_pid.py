"""A Python PID that sends malformed commands on purpose, for the valve driver's refusals
(``test_controller.py``): ``PYTHONPATH=python/tests frsba up --controller python:misbehaving_pid``.

Samples of the tracking episode, each block its own rule of the valve driver:

- ``NAN_AT``: the charging duty is NaN (``non_finite``);
- ``OVER_AT``: the charging duty is 1.5 (``duty_out_of_range``);
- ``STALE_AT``: before the proper command, one whose sequence is 3 samples old (dropped by the
  driver as not newer than the window it produced: ``stale_dropped``).

Every other sample gets the PID's command.
"""

from __future__ import annotations

import math

from frsba import wire
from frsba.controller import main, sample_time_ns
from frsba.examples.pid import Pid

NAN_AT = range(400, 410)
OVER_AT = range(600, 610)
STALE_AT = range(800, 805)
STALE_BY = 3


class MisbehavingPid(Pid):
    def commands(self, episode, m, out):
        (c,) = super().commands(episode, m, out)
        if m.k in NAN_AT:
            c.duty[0], c.duty[1], c.mode = math.nan, 0.0, wire.MODE_CHARGE
        elif m.k in OVER_AT:
            c.duty[0], c.duty[1], c.mode = 1.5, 0.0, wire.MODE_CHARGE
        elif m.k in STALE_AT:
            old = wire.CommandSample.from_buffer_copy(c)
            k = m.k - STALE_BY
            old.header.seq = k
            old.header.sample_time_ns = sample_time_ns(k, episode.sample_hz)
            old.measurement_seq = k
            return [old, c]
        return [c]


if __name__ == "__main__":
    raise SystemExit(main(MisbehavingPid))
