"""The Tello-SDK path (``skylamp fly``, ``skylamp setup-ap``).

A flight text is parsed whole, then flown straight over the Tello transport; the flight log
records it.
"""
