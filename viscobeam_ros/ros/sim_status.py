"""The simulator's status on ``/diagnostics``: one message per wall-clock second.

:func:`diagnostics_status` turns the core's status numbers
(:meth:`~viscobeam_ros.rig.core.SimulatorCore.status`) into level, message and key/values;
the simulator node (:mod:`~viscobeam_ros.ros.simulator_node`) publishes them.  The keys:
docs/simulator.md, "Diagnostics keys".
"""

from __future__ import annotations

from ..rig.core import NS, CoreStatus
from .diagnostics import ERROR, OK, WARN

#: Minimum interval between two warnings of the same kind (rejected commands, overruns), s.
WARN_THROTTLE = 5.0


def diagnostics_status(status: CoreStatus, dt: float, rate: int, stall: str | None
                       ) -> tuple[bytes, str, dict[str, str], str | None]:
    """Level, message, key/values of the status, and the overrun warning to log (or ``None``).

    Parameters
    ----------
    status : CoreStatus
        The core's numbers, read in one go.
    dt : float
        Tick, s.
    rate : int
        Tick rate, Hz.
    stall : str or None
        What a stalled lock-step wait waits for (one line), or ``None``.
    """
    window, counts = status.window, status.counters
    overrun_warning = None
    failure = status.failure
    if failure is not None:
        level, message = ERROR, (failure if status.fatal is not None
                                 else f"integration stopped: {failure}")
    elif not status.active:
        level, message = OK, "inactive"
    elif window.overruns:
        level = WARN
        message = f"{window.overruns} overruns in the last {window.wall:.1f} s"
        overrun_warning = (f"{window.overruns} overrun(s) in the last {window.wall:.1f} s "
                           f"({counts.overruns} total, max lateness "
                           f"{counts.max_late_ns / 1e6:.2f} ms)")
    elif status.paused:
        level, message = OK, "paused"
    else:
        level, message = OK, f"running at {window.rtf:.3f}x real time"
    applied = status.applied
    values = {
        "sim_time_s": f"{status.ticks * dt:.6f}", "ticks": str(status.ticks),
        "rate_hz": str(rate), "real_time_factor_target": f"{status.rtf:g}",
        "real_time_factor_achieved": f"{window.rtf:.4f}",
        "ticks_in_window": str(window.ticks),
        "period_p50_ms": f"{window.p50 * 1e3:.4f}", "period_p99_ms": f"{window.p99 * 1e3:.4f}",
        "period_max_ms": f"{window.pmax * 1e3:.4f}",
        "tick_busy_mean_ms": f"{window.busy * 1e3:.4f}",
        "overruns_total": str(counts.overruns), "overruns_in_window": str(window.overruns),
        "max_lateness_ms": f"{counts.max_late_ns / 1e6:.4f}",
        "slips_total": str(counts.slips), "slipped_s": f"{counts.slipped_ns / NS:.6f}",
        "paused": str(status.paused).lower(), "integration_ok": str(failure is None).lower(),
        "voltage_applied_v": f"{applied[0]:.6g}",
        "disturbance_applied_nm": f"{applied[1]:.6g}",
        "watchdog_tripped": str(status.watchdog).lower(),
        "commands_rejected": str(counts.rejected), "commands_clipped": str(counts.clipped),
        "theta_rad": f"{status.theta:.9g}", "theta_dot_rad_s": f"{status.omega:.9g}",
        "tip_deflection_m": f"{status.tip:.9g}",
        "newton_iterations_mean": f"{status.mean_iterations:.3f}",
        "newton_unconverged": str(status.unconverged),
        "actuator_mode": status.mode, "sensors_ideal": str(status.ideal).lower(),
    }
    gate = status.lockstep
    if gate is not None:
        values.update({"lockstep_waiting": str(gate.awaiting).lower(),
                       "lockstep_waits": str(gate.waits),
                       "lockstep_missed_commands": str(gate.missed),
                       "lockstep_resent": str(gate.resent),
                       "lockstep_wait_s": f"{gate.waited_ns / NS:.3f}"})
        if stall is not None and level == OK:
            level, message = WARN, stall
        elif gate.missed and level == OK:
            level, message = WARN, f"{gate.missed} lock-step commands missed"
    return level, message, values, overrun_warning
