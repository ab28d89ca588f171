"""Flying on the SITL and judging from its truth.

The embedded and lockstep stacks, the verdict and the SITL's evidence, regression suites and
plan-holds campaigns. With :mod:`gcs.fuzz`, the only part of the station that starts
simulated drones (``tests/test_layering.py`` holds the rest of ``gcs`` to that).
"""
