"""Flight keys: the identity of a sweep's flight.

:func:`flight_key` is the SHA-256 of a flight's full scenario configuration and the
tubefly version; it names the flight's part file (:mod:`~tubefly.experiments.sweeps.store`),
so a rerun skips the flights already done and another configuration or tubefly version
flies again.
"""

from __future__ import annotations

import hashlib

from tubefly import __version__
from tubefly.sim.scenario import Scenario

__all__ = ["flight_key"]


def flight_key(scenario: Scenario) -> str:
    """SHA-256 (hex) of the scenario's full configuration and the tubefly version."""
    text = scenario.model_dump_json() + "\ntubefly " + __version__
    return hashlib.sha256(text.encode()).hexdigest()
