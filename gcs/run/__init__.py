"""A run over MAVLink (``skylamp run``/``demo``).

The dispatcher decides (sans-I/O), the orchestrator carries its decisions out on a link, the
pipeline strings plan → connect → fly → judge → report together, and the run folder keeps it.
"""
