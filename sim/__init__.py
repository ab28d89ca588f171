"""The software-in-the-loop Tello: UDP servers that act like the drone, swarm launcher, faults."""
