"""Lockstep simulation: the whole stack in one thread on one virtual clock.

:mod:`sim.lockstep.clock` (:class:`VirtualClock`, time that moves only when told),
:mod:`sim.lockstep.network` (:class:`DatagramNetwork`, seeded in-memory UDP) and
:mod:`sim.lockstep.loop` (:class:`Lockstep`, the scheduler that jumps the clock to the earliest
deadline any component reports). The stack assembled on them (SITL, transport, bridge,
station) is :mod:`gcs.sitl.lockstep`; ``docs/simulation.md`` has the theory of operation.
"""
