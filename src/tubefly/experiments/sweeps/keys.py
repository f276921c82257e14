"""Flight keys: the identity of a sweep's flight.

:func:`flight_key` is the SHA-256 of everything a flight depends on: its full scenario
configuration (every value, defaults included), the *contents* of every file it reads
(the vehicle file, a world file), the tubefly version and a hash of the package's
sources (:func:`source_hash`). It names the flight's part file
(:mod:`~tubefly.experiments.sweeps.store`), so a rerun skips the flights already done,
and a changed input (a vehicle's mass edited in place, another world file, a code
change) is flown again. File *paths* are not part of the key: the same contents at
another path is the same flight.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from tubefly import __version__
from tubefly._cache import package_hash
from tubefly.sim.scenario import FlightInputs, Scenario

__all__ = ["flight_key", "source_hash"]


def source_hash() -> str:
    """SHA-256 (hex) of the tubefly package's Python sources (paths and bytes, sorted)."""
    return package_hash()


def _sha(text: str) -> str:
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def flight_key(flight: FlightInputs | Scenario) -> str:
    """SHA-256 (hex) of a flight's configuration, input contents, version and sources.

    A bare :class:`Scenario` has its files read (as :func:`load_inputs` would).
    """
    if isinstance(flight, Scenario):
        flight = load_inputs_of(flight)
    config = flight.scenario.model_dump(mode="json")
    config["vehicle"] = _sha(flight.vehicle_text)  # contents, not the path
    if flight.world_text is not None and isinstance(config.get("world"), dict):
        config["world"]["name"] = _sha(flight.world_format + "\n" + flight.world_text)
    text = json.dumps(
        {
            "scenario": config,
            "tubefly": __version__,
            "sources": source_hash(),
        },
        sort_keys=True,
    )
    return hashlib.sha256(text.encode()).hexdigest()


def load_inputs_of(scenario: Scenario) -> FlightInputs:
    """The :class:`FlightInputs` of an already validated scenario (its files read now)."""
    from tubefly.params import read_text, resolve_shipped

    vpath = resolve_shipped(scenario.vehicle, "vehicles")
    world_text, world_format = None, ".toml"
    if scenario.world is not None and scenario.world.is_file:
        wpath = Path(scenario.world.name)
        world_text, world_format = read_text(wpath, "world file"), wpath.suffix.lower()
    return FlightInputs(scenario, read_text(vpath, "vehicle"), vpath.name, world_text, world_format)
