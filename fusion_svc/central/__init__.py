"""Central: fuse the local camera tracks, gate them, and run the LQG controller of the bladder.

Data flow, one module per step::

    track pipes → fusion.py (Fuser: naive, fusion_bsc, fusion_ci, fusion_kf, fusion_imm)
                  noise.py (each camera's real noise from the tracker innovations)
                → safety.py (healthy sensors, hold)
                  disagreement.py (CUSUM on the cameras' depth difference → beam_hold)
                → lqg.py (published LQG: LQR + steady-state Kalman filter, reference tracking)
                → command pipe
    core.py      one tick of the above, pure;   loop.py  the process (pipes, timer, status)
    reference.py the reference depth and its script
"""
