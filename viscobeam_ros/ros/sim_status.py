"""The simulator's status on ``/diagnostics``: one message per wall-clock second.

:class:`SimulatorStatus` is a base of the simulator node's behaviour
(:class:`~viscobeam_ros.ros.simulator_node.SimulationMixin`); it reads the loop's counters
and the state under the node's locks and publishes level, message and key/values.  The keys:
docs/simulator.md, "Diagnostics keys".
"""

from __future__ import annotations

import time

from .diagnostics import ERROR, OK, WARN

#: Minimum interval between two warnings of the same kind (rejected commands, overruns), s.
WARN_THROTTLE = 5.0
_NS = 1_000_000_000


class SimulatorStatus:
    """The ``/diagnostics`` timer callback of the simulator (a mixin of its node class)."""

    def _on_diagnostics(self) -> None:
        """Publish the status.  Everything is read in one go under the node's locks as its
        rules name them: the state lock for the simulation (state, stepper statistics),
        the command lock for counters, flags and the watchdog (the loop thread writes both)."""
        now = time.monotonic_ns()
        with self._exclusive_state(), self._lock:
            ticks, paused, failure = self._ticks, self._paused, self._failure
            active, fatal = self._active, self.fatal_error
            applied, rtf, watchdog = self._applied, self._rtf, self._watchdog_tripped
            x = self._sim.x
            lay = self._sim.system.layout
            theta, omega, tip = x[lay.theta], x[lay.omega], x[lay.tip]
            iterations = self._sim.stepper.stats
            mean_iterations, unconverged = iterations.mean_iterations, iterations.unconverged
            window = self._stats.take(now, ticks, self._dt)
            stats = self._stats
            overruns, max_late_ns = stats.overruns, stats.max_late_ns
            slips, slipped_ns = stats.slips, stats.slipped_ns
            rejected, clipped = stats.rejected, stats.clipped
            mode, ideal = self._model.actuator.mode, self._sensors.ideal
            gate = self._gate
            lockstep = None if gate is None else (gate.awaiting, gate.waits, gate.missed,
                                                  gate.resent, gate.waited_ns)
        stall = self.stall_text()
        if failure is not None:
            level, message = ERROR, (failure if fatal is not None
                                     else f"integration stopped: {failure}")
        elif not active:
            level, message = OK, "inactive"
        elif window.overruns:
            level = WARN
            message = f"{window.overruns} overruns in the last {window.wall:.1f} s"
            self.get_logger().warn(
                f"{window.overruns} overrun(s) in the last {window.wall:.1f} s "
                f"({overruns} total, max lateness {max_late_ns / 1e6:.2f} ms)",
                throttle_duration_sec=WARN_THROTTLE)
        elif paused:
            level, message = OK, "paused"
        else:
            level, message = OK, f"running at {window.rtf:.3f}x real time"
        values = {
            "sim_time_s": f"{ticks * self._dt:.6f}", "ticks": str(ticks),
            "rate_hz": str(self._rate), "real_time_factor_target": f"{rtf:g}",
            "real_time_factor_achieved": f"{window.rtf:.4f}",
            "ticks_in_window": str(window.ticks),
            "period_p50_ms": f"{window.p50 * 1e3:.4f}", "period_p99_ms": f"{window.p99 * 1e3:.4f}",
            "period_max_ms": f"{window.pmax * 1e3:.4f}",
            "tick_busy_mean_ms": f"{window.busy * 1e3:.4f}",
            "overruns_total": str(overruns), "overruns_in_window": str(window.overruns),
            "max_lateness_ms": f"{max_late_ns / 1e6:.4f}",
            "slips_total": str(slips), "slipped_s": f"{slipped_ns / _NS:.6f}",
            "paused": str(paused).lower(), "integration_ok": str(failure is None).lower(),
            "voltage_applied_v": f"{applied[0]:.6g}",
            "disturbance_applied_nm": f"{applied[1]:.6g}",
            "watchdog_tripped": str(watchdog).lower(),
            "commands_rejected": str(rejected), "commands_clipped": str(clipped),
            "theta_rad": f"{theta:.9g}", "theta_dot_rad_s": f"{omega:.9g}",
            "tip_deflection_m": f"{tip:.9g}",
            "newton_iterations_mean": f"{mean_iterations:.3f}",
            "newton_unconverged": str(unconverged),
            "actuator_mode": mode, "sensors_ideal": str(ideal).lower(),
        }
        if lockstep is not None:
            awaiting, waits, missed, resent, waited_ns = lockstep
            values.update({"lockstep_waiting": str(awaiting).lower(),
                           "lockstep_waits": str(waits),
                           "lockstep_missed_commands": str(missed),
                           "lockstep_resent": str(resent),
                           "lockstep_wait_s": f"{waited_ns / _NS:.3f}"})
            if stall is not None and level == OK:
                level, message = WARN, stall
            elif missed and level == OK:
                level, message = WARN, f"{missed} lock-step commands missed"
        self._diag.publish(level, message, values)
