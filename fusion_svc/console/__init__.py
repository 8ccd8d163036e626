"""The operator console: a live web page and ``/metrics``, reading the taps and status files.

The console watches; it does not steer. Every operator action (set-point, hold, vent, e-stop
and its clear) runs the same CLI command an operator would type, as a subprocess
(:mod:`fusion_svc.console.actions`), so the console holds no control logic of its own.

- :mod:`~fusion_svc.console.access`: the token, loopback-by-default, who may view and act.
- :mod:`~fusion_svc.console.feed`: the taps (opened only while someone watches), the sim
  world, the beam permit as shown, the 60 s history.
- :mod:`~fusion_svc.console.procs`: the process table from the status files and psutil, and
  the events derived from its changes.
- :mod:`~fusion_svc.console.metrics`: the Prometheus collector.
- :mod:`~fusion_svc.console.actions`: operator action → CLI argv → subprocess.
- :mod:`~fusion_svc.console.server`: the aiohttp application; :mod:`~fusion_svc.console.command`:
  ``fusion-svc console``, the process around it.

The web stack (aiohttp) and prometheus-client are the ``console`` extra; only ``server`` and
``metrics`` import them.
"""
