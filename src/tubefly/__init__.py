"""tubefly: robust, provably safe high-speed quadrotor navigation in simulation.

Implements Lopez, Slotine, How, "Robust Collision Avoidance via Sliding Control",
ICRA 2018: a Composite Adaptive Sliding Controller (CASC) whose tracking-error tube
is fed to a local planner as a collision buffer.
"""

from tubefly._cache import configure as _configure_compile_cache

__version__ = "0.1.0"

_configure_compile_cache()  # before any kernel is compiled (tubefly/_cache.py)
