"""The bounds of the physical inputs every interface accepts: the command line (``cli/``) and
the ROS parameters (``ros/parameters.py``) both read them here, so a value one accepts the
other accepts too.  docs/simulator.md, "Parameters"; docs/model.md, "Parameters".
"""

from __future__ import annotations

#: Largest hub angle of a rest state or a reference, rad (about 1,600 turns: beyond it a
#: float64 angle keeps less than a microradian).
MAX_ANGLE = 1e4
#: Largest hub rate of an input, rad/s (95,000 rpm): the centrifugal stiffening (omega^2)
#: stays a finite number for every model of the parameter ranges.
MAX_RATE = 1e4
#: Largest motor voltage of a command or an input, V (the simulator's ``voltage_limit`` at
#: most).
MAX_VOLTAGE = 1e4
#: Smallest supply voltage limit of the amplifier (``voltage_limit``), V.
MIN_VOLTAGE_LIMIT = 1e-3
#: Largest hub torque of a command or an input, N m (the simulator's ``disturbance_limit``
#: at most).
MAX_TORQUE = 1e6
#: Most integrator substeps per step (``--substeps``, the simulator's ``substeps``).
MAX_SUBSTEPS = 1000
