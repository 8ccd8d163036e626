"""The simulated testbed: bladder plant, shared world state, synthetic RGB-D cameras.

The product reaches it only through start-up choices, by module name: ``--source sim`` loads
:mod:`.capture` (the camera source) and ``--backend sim`` loads :mod:`.backend` (the valve
backend). Those two import the product's interfaces; nothing in ``local_tracker``, ``central``
or ``actuator`` imports the sim.
"""
