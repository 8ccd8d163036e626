"""Gating: which cameras the fusion may use at a tick, and why the beam is held.

:mod:`.health` says which sensors are healthy (timeouts, tracker states) and when the loop
must hold; :mod:`.base` declares the disagreement tests' interface and their one result type;
:mod:`.cusum` and :mod:`.window` are the tests; :mod:`.camera_gate` runs the test and keeps a
camera it names out of the fusion.
"""
