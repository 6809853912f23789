"""Helpers shared by the model and integrator test modules."""

import numpy as np


def random_state(system, rng, scale=0.01):
    """A random state of ``system``: smooth deflections, fast rates, a turning hub (and a
    slightly twisted flexible joint, an armature current where there are)."""
    lay = system.layout
    x = np.zeros(lay.size)
    s = system.beam.x / system.beam.x[-1]
    x[lay.w] = scale * rng.uniform(-1, 1) * s ** 2 + scale * rng.uniform(-1, 1) * s ** 3
    x[lay.wdot] = scale * 100 * rng.normal(size=system.beam.n)
    x[lay.theta], x[lay.omega] = rng.normal(size=2) * 3
    if lay.flexible_joint:
        x[lay.motor_angle] = x[lay.theta] + 0.01 * rng.normal()
        x[lay.motor_rate] = x[lay.omega] + rng.normal()
    if lay.has_current:
        x[0] = rng.normal()
    return x


def run(stepper, x, u, steps):
    """States ``x, x_1, .., x_steps`` of ``steps`` calls of ``stepper.advance`` with ``u``
    held, shape (steps + 1, state size)."""
    out = [x]
    for _ in range(steps):
        x = stepper.advance(x, u)
        out.append(x)
    return np.array(out)
