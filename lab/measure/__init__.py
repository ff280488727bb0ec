"""One-off measurements of the twin and the firmware (``python -m lab.measure.twin``)."""
