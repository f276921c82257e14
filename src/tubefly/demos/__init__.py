"""Demonstrations outside the flight software: the 1-DOF sliding controller (Sec. III-IV)."""
