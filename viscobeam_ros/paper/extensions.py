"""The model extensions (tip payload, flexible joint, friction): frequency studies and figure.

The finite-difference frequencies come from the state space (:func:`~viscobeam_ros.model.
statespace.linearize`), the references from the exact frequency equation of
:mod:`~viscobeam_ros.paper.continuum`; :func:`figure_extensions` shows both against payload
mass and joint stiffness.  Validation rows: :mod:`~viscobeam_ros.paper.validation` and
docs/validation.md; the model: docs/model.md, "Extensions".
"""

from __future__ import annotations

import numpy as np

from ..model.parameters import ArmParameters
from ..model.statespace import linearize, modal_summary
from ..model.system import ArmSystem
from ..viz.spec import Curve, FigureData, Panel
from .common import FIGURE_FILES, FULL, StudySettings
from .continuum import frequencies as continuum_frequencies

#: Modes shown and checked.
MODES = 3
#: Payload masses of the figure's sweep, kg (the Table 1 link is 1 kg: m / (rho L) = mass).
FIGURE_PAYLOADS = np.linspace(0.0, 2.0, 21)
#: Joint stiffnesses of the figure's sweep, N m/rad.
FIGURE_STIFFNESSES = np.logspace(0.0, 6.0, 21)
#: Every this many sweep points the continuum reference is drawn as a marker.
MARKER_EVERY = 4
#: Segments of the figure's state space (full settings; the quick ones use half).
FIGURE_SEGMENTS = 32
#: The undamped Table 1 arm of the frequency studies (eta = 0: the modes are the
#: undamped natural frequencies the continuum equation gives).
UNDAMPED = {"beam.viscosity": 0.0}


def model(**values) -> ArmParameters:
    """The Table 1 parameters with dotted overrides given as ``payload__mass=0.5``."""
    return ArmParameters().with_values({**UNDAMPED, **{k.replace("__", "."): v
                                                       for k, v in values.items()}})


def motor_side(params: ArmParameters) -> float:
    """``N^2 J_m`` of ``params``, kg m^2 (the motor side of a flexible joint)."""
    return params.motor.gear_ratio ** 2 * params.motor.rotor_inertia


def state_space_frequencies(params: ArmParameters, segments: int, drive: str = "torque",
                            count: int = MODES) -> np.ndarray:
    """First ``count`` oscillatory frequencies (rad/s) of the linearised arm at rest
    (``viscobeam statespace``), shape (count,)."""
    system = ArmSystem(params.with_values({"beam.segments": segments}), drive)
    modes = [m.frequency for m in modal_summary(linearize(system)) if m.oscillatory]
    return np.array(modes[:count])


def clamped_frequencies(params: ArmParameters, segments: int,
                        count: int = MODES) -> np.ndarray:
    """First ``count`` frequencies (rad/s) of the finite-difference beam with the hub held."""
    system = ArmSystem(params.with_values({"beam.segments": segments}), "torque")
    return system.beam.natural_frequencies_clamped()[:count]


def continuum(params: ArmParameters, clamped: bool = False, count: int = MODES) -> np.ndarray:
    """The continuum reference of ``params`` (torque drive: the motor side of a flexible
    joint is ``N^2 J_m``, a rigid joint's hub carries no rotor), rad/s."""
    side = motor_side(params) if params.joint.flexible else 0.0
    return continuum_frequencies(params, count, clamped, side)


def observed_order(values: dict[int, np.ndarray], exact: np.ndarray) -> np.ndarray:
    """``log2(e_{n/2} / e_n)`` of the finest two ``n`` of ``values`` (``{n: frequencies}``)."""
    coarse, fine = sorted(values)[-2:]
    return np.log2(np.abs(values[coarse] - exact) / np.abs(values[fine] - exact))


def figure_extensions(settings: StudySettings = FULL) -> FigureData:
    """First three frequencies of the free arm against payload mass and joint stiffness.

    Finite differences from the state space (torque drive, Table 1 arm, eta = 0) as lines,
    the exact continuum frequency equation as markers; the stiffness sweep carries a 0.5 kg
    payload, and its rigid-joint limit (hub plus ``N^2 J_m``) is drawn dashed.
    """
    segments = FIGURE_SEGMENTS // (2 if settings.quick else 1)
    hz = 1.0 / (2.0 * np.pi)
    payload = np.array([state_space_frequencies(model(payload__mass=m), segments)
                        for m in FIGURE_PAYLOADS]) * hz
    joint_payload = 0.5
    joint = np.array([state_space_frequencies(model(payload__mass=joint_payload,
                                                    joint__flexible=True,
                                                    joint__stiffness=k), segments)
                      for k in FIGURE_STIFFNESSES]) * hz
    rigid_limit = state_space_frequencies(
        model(payload__mass=joint_payload,
              hub__inertia=ArmParameters().hub.inertia + motor_side(ArmParameters())),
        segments) * hz
    marks = slice(None, None, MARKER_EVERY)
    ref_payload = np.array([continuum(model(payload__mass=m))
                            for m in FIGURE_PAYLOADS[marks]]) * hz
    ref_joint = np.array([continuum(model(payload__mass=joint_payload, joint__flexible=True,
                                          joint__stiffness=k))
                          for k in FIGURE_STIFFNESSES[marks]]) * hz
    curves_a, curves_b = [], []
    for k in range(MODES):
        first = k == 0              # one legend entry per kind; the colour is the mode
        curves_a += [Curve(FIGURE_PAYLOADS, payload[:, k],
                           f"finite differences, n = {segments}" if first else "", color=k),
                     Curve(FIGURE_PAYLOADS[marks], ref_payload[:, k],
                           "exact frequency equation" if first else "", color=k, line="",
                           marker="o")]
        curves_b += [Curve(FIGURE_STIFFNESSES, joint[:, k],
                           f"finite differences, n = {segments}" if first else "", color=k),
                     Curve(FIGURE_STIFFNESSES[marks], ref_joint[:, k],
                           "exact frequency equation" if first else "", color=k, line="",
                           marker="o"),
                     Curve(FIGURE_STIFFNESSES[[0, -1]], np.full(2, rigid_limit[k]),
                           "rigid joint (k_j → ∞)" if first else "", color=k, line="--",
                           width=1.0)]
    ylabel = "modes 1, 2, 3 [Hz]"
    panels = (Panel(ylabel, tuple(curves_a), xlabel="tip payload mass m_p [kg] "
                    "(= m_p / ρL)", yscale="log", title="(a) against the payload (rigid joint)",
                    legend_loc="upper right"),
              Panel(ylabel, tuple(curves_b), xlabel="joint stiffness k_j [N m/rad]",
                    xscale="log", yscale="log", legend_loc="lower right",
                    title=f"(b) against the joint stiffness (payload {joint_payload:g} kg, "
                          "motor side N²J_m = 0.115 kg m²)"))
    columns = {"payload_mass [kg]": FIGURE_PAYLOADS,
               **{f"f{k + 1}_payload [Hz]": payload[:, k] for k in range(MODES)},
               "joint_stiffness [N m/rad]": FIGURE_STIFFNESSES,
               **{f"f{k + 1}_joint [Hz]": joint[:, k] for k in range(MODES)}}
    summary: dict[str, float | str] = {}
    for k in range(MODES):
        summary[f"mode {k + 1} without payload [Hz]"] = float(payload[0, k])
        summary[f"mode {k + 1} with a 2 kg payload [Hz]"] = float(payload[-1, k])
        summary[f"mode {k + 1}, joint k = 1 N m/rad [Hz]"] = float(joint[0, k])
        summary[f"mode {k + 1}, rigid-joint limit [Hz]"] = float(rigid_limit[k])
    worst = max(float(np.max(np.abs(payload[marks] / ref_payload - 1.0))),
                float(np.max(np.abs(joint[marks] / ref_joint - 1.0))))
    summary["largest relative difference to the exact frequencies"] = worst
    return FigureData("extensions", FIGURE_FILES["extensions"],
                      "Payload and flexible joint: first three frequencies of the free arm "
                      "(Table 1, η = 0, torque drive)", panels, columns,
                      summary, "A tip payload lowers every mode; a soft joint adds a low "
                      "joint mode and the link modes approach the rigid-joint ones as k_j "
                      "grows.")
