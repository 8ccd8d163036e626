"""Control: the controller of the bladder and the reference it steers to.

:mod:`.lqg` is the published LQG design; :mod:`.reference` the reference depth and its script.
"""
