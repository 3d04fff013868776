"""frsba on the iceoryx2 bus from Python.

- :mod:`frsba.wire`: ctypes mirrors of the Rust wire types, their enums, the topic names and the
  bus constants (generated from the Rust source: ``cargo run --release -p frsba-wire-mirrors``).
- :mod:`frsba.run`: the iceoryx2 domain of a running ``frsba up`` and joining it.
- :mod:`frsba.live`: the live measurement and command streams as numpy arrays.
- :mod:`frsba.recording`: a ``recording.mcap`` (or a run directory) as one table per topic.
- :mod:`frsba.bus`, :mod:`frsba.controller`, :mod:`frsba.examples`: publishing, doorbells and a
  controller written in Python in the controller's slot.

docs/python.md says how to use them.
"""

__all__ = ["wire", "run", "live", "recording"]
