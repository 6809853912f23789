"""Hub-angle controllers (PD, LQG), their designs, and the offline closed loop.

Public API: :mod:`.design` (``PDDesign``, ``LQGDesign``, ``Measurement``),
:func:`.controllers.make_controller`, :func:`.closed_loop.closed_loop` and
:func:`.closed_loop.manoeuvre_metrics`.  Control laws and results: docs/control.md.
"""
