"""Control: the controller of the bladder, the reference it steers to, and the trajectory.

:mod:`.base` declares the controller interface; :mod:`.lqg` is the published LQG design
(``paper-lqg``), :mod:`.lqi` the LQG with integral action and anti-windup (``lqi``);
:mod:`.reference` the set-point, its script and its limits; :mod:`.trajectory` the rate- and
acceleration-limited move from one set-point to the next.
"""
