"""fusion-svc: vision-guided soft-robot head positioning for maskless radiotherapy.

Data flow (and package layout): ``local_tracker`` (capture → detect → depth → local KF)
→ ``wire``/``pipes`` → ``central`` (fuse → LQG) → ``wire``/``pipes`` → ``actuator`` (valves).
``sim`` is the simulated testbed, ``sysid`` the identification toolkit.
"""

__version__ = "0.1.0"
