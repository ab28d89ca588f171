"""The station's MAVLink link.

One I/O edge (:mod:`~gcs.link.mavlink_gcs`) and the sans-I/O cores it feeds: commands and
their acknowledgements, the mission upload, parameters, and each vehicle's telemetry.
"""
