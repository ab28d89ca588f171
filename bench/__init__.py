"""Benchmarks, not tests: each script prints its figures and its baseline from one run.

A package only so that mypy names the scripts ``bench.*``, apart from the packages they time.
"""
