"""``skylamp fuzz``: seeded fault schedules, runs judged from the SITL's truth, shrinking.

:mod:`gcs.fuzz.schedule` draws what goes wrong, :mod:`gcs.fuzz.engine` flies and judges,
:mod:`gcs.fuzz.shrink` reduces a failure to its fewest faults, :mod:`gcs.fuzz.junit` reports.
"""
