"""Optional adapters of tubefly's flight controller to other simulators.

Each adapter lives in its own module and is installed as an extra, e.g.
``pip install tubefly[rotorpy]`` for :mod:`tubefly.integrations.rotorpy`.
"""
