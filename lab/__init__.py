"""The lab: benchmarks, soaks, fault injection and measurements of the product.

Nothing in ``hil``, ``trajectories``, ``sim`` or ``firmware_proto`` imports it
(``scripts/check_layers.py`` holds that); ``stewart-hil bench|soak|faults`` load
their commands from it by name (``hil.cli``).
"""
