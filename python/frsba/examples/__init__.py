"""Controllers written in Python for frsba's pipeline (``python -m frsba.examples.pid``)."""
