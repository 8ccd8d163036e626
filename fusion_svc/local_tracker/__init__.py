"""One camera's tracker, laid out as its data flow.

===================  ===========================================================
``capture.py``       the capture interface (:class:`RGBDFrame`, ``Source``, ``open_source``)
``capture_*.py``     the sources: ``freenect``, ``freenect2``, ``replay``, ``depth-log``
                     (``sim`` is :mod:`fusion_svc.sim.capture`, loaded by name)
``pacing.py``        the one pacing policy of the self-paced sources (``t_capture`` = delivery)
``frame_saver.py``   ``--save-frames``: the background recorder of the replay format
``detect.py``        grey + equalise, downsample, Haar face (ROI tracking) then eyes
``backends.py``      where the cascades run: ``cpu``, ``opencl`` (``cv2.UMat``), ``cuda``
``depth.py``         median of valid depth in windows at the eyes, calibration
``kf.py``            the local Kalman filter on ``x = [d, ḋ]`` (pure steps)
``state.py``         ``warming_up → tracking ↔ searching → lost``
``pipeline.py``      detect → depth → KF → phase for one frame, no I/O
``loop.py``          ``fusion-svc tracker``: source → pipeline → ``track`` pipe + status
===================  ===========================================================
"""
