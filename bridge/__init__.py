"""Tello transport (UDP command/reply, state stream) and the MAVLink vehicle per Tello."""
