"""Central: fuse the local camera tracks, gate them, and control the bladder.

The folders are the tick, in its order::

    track pipes → fusion/   (Fuser: naive, bar_shalom_campo, ci, centralized, adaptive, slow;
                             noise.py each camera's real noise, crosscov.py the tracks'
                             cross-covariance)
                → gate/     (health.py healthy sensors and hold; cusum.py / window.py camera
                             disagreement → beam_hold; camera_gate.py the shifted camera out)
                → control/  (lqg.py the published LQG; reference.py the reference depth)
                → command pipe
    core.py      one tick of the above, pure;   loop.py  the process (pipes, clock, status)

``loop`` imports ``core``, ``core`` imports ``fusion``, ``gate`` and ``control``, and never back
(the import-linter contracts in ``pyproject.toml``).
"""
