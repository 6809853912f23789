"""The robot model of the arm as URDF, generated from the parameters, and its joint angles.

ROS-free.  :func:`robot_description` writes the URDF: a hub link on a continuous hub joint,
then the link as a chain of ``n`` rigid links of length ``h = L / n`` joined by virtual
revolute joints, one at each finite-difference node, and a ``beam_tip`` frame at the end.
:func:`virtual_joints` gives the joint angles (and rates) that make the chain follow the
deflected shape: each link is the chord between two nodes, so the chain's tip has exactly the
tip deflection ``w_n`` across the link.  ``python -m viscobeam_ros.io.urdf [--config FILE]``
prints it (``urdf/viscobeam_arm.urdf`` is the default config's, checked by a test).  Frames,
joints and the angles: docs/simulator.md, "Robot model".
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field
from typing import Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from ..errors import ConfigError
from ..model.parameters import ArmParameters, ParameterError

#: Name of the robot in the URDF.
ROBOT_NAME = "viscobeam_arm"
#: Default names of the fixed frame and of the hub joint (the simulator's ``frame_id`` and
#: ``joint_name`` parameters).
BASE_LINK = "base_link"
HUB_JOINT = "hub_joint"
HUB_LINK = "hub_link"
#: Default name of the motor-side joint (gearbox output) of a flexible joint in joint_states.
MOTOR_JOINT = "motor_joint"
#: Virtual joint ``j`` (at node ``j``, ``j = 0..n-1``) and the link from node ``j`` to ``j+1``.
BEAM_JOINT = "beam_joint_{}"
BEAM_LINK = "beam_link_{}"
#: Frame at the end of the chain (the tip), and the fixed joint that carries it.
TIP_LINK = "beam_tip"
TIP_JOINT = "beam_tip_joint"
#: Drawn size of the link's cross-section (the model knows only EI and rho, not the section):
#: thickness in the bending plane and width along the hub axis, m.
VISUAL_THICKNESS = 0.004
VISUAL_WIDTH = 0.04
#: Drawn height of the hub cylinder, and its radius when ``beam.hub_radius`` is 0, m.
HUB_HEIGHT = 0.05
MIN_HUB_RADIUS = 0.01
#: Limits of a virtual joint: a chord turns by less than a right angle; the joints are not
#: actuated (effort and velocity limits 0).
VIRTUAL_LIMIT = math.pi / 2
#: Digits of the numbers written.
DIGITS = 12


@dataclass(frozen=True)
class Link:
    """One ``<link>``: optional box or cylinder visual and inertial."""

    name: str
    visual: str = ""
    inertial: str = ""


@dataclass(frozen=True)
class Joint:
    """One ``<joint>``: type, parent, child, origin ``xyz``, axis and limits."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    limits: tuple[float, float] | None = None


@dataclass
class _Robot:
    links: list[Link] = field(default_factory=list)
    joints: list[Joint] = field(default_factory=list)

    def attach(self, joint: Joint, link: Link) -> str:
        self.joints.append(joint)
        self.links.append(link)
        return link.name


def _num(value: float) -> str:
    text = f"{value:.{DIGITS}g}"
    return "0" if text == "-0" else text


def _xyz(values: Sequence[float]) -> str:
    return " ".join(_num(v) for v in values)


def _box_link(name: str, length: float, mass: float) -> Link:
    """A straight piece of the link along its x axis, from 0 to ``length``."""
    origin = f'<origin xyz="{_xyz((length / 2, 0, 0))}" rpy="0 0 0"/>'
    visual = (f'<visual>{origin}<geometry><box size="'
              f'{_xyz((length, VISUAL_THICKNESS, VISUAL_WIDTH))}"/></geometry>'
              f'<material name="link"/></visual>')
    # a slender rod about its centre: m h^2 / 12 about y and z; about x from the drawn section
    rod = mass * length ** 2 / 12
    axial = mass * (VISUAL_THICKNESS ** 2 + VISUAL_WIDTH ** 2) / 12
    inertial = (f'<inertial>{origin}<mass value="{_num(mass)}"/><inertia ixx="{_num(axial)}" '
                f'ixy="0" ixz="0" iyy="{_num(rod)}" iyz="0" izz="{_num(rod)}"/></inertial>')
    return Link(name, visual, inertial)


def robot_elements(params: ArmParameters | None = None, base_link: str = BASE_LINK,
                   hub_joint: str = HUB_JOINT) -> tuple[list[Link], list[Joint]]:
    """Links and joints of the robot model, parents before children."""
    params = params or ArmParameters()
    beam = params.beam
    h = beam.step
    robot = _Robot([Link(base_link)])
    radius = max(beam.hub_radius, MIN_HUB_RADIUS)
    hub_visual = (f'<visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><cylinder radius="'
                  f'{_num(radius)}" length="{_num(HUB_HEIGHT)}"/></geometry>'
                  f'<material name="hub"/></visual>')
    parent = robot.attach(Joint(hub_joint, "continuous", base_link, HUB_LINK),
                          Link(HUB_LINK, hub_visual))
    for j in range(beam.segments):
        xyz = (beam.hub_radius if j == 0 else h, 0.0, 0.0)
        parent = robot.attach(
            Joint(BEAM_JOINT.format(j), "revolute", parent, BEAM_LINK.format(j), xyz,
                  (-VIRTUAL_LIMIT, VIRTUAL_LIMIT)),
            _box_link(BEAM_LINK.format(j), h, beam.mass_per_length * h))
    # the tip frame; a payload (a mass and inertia at the tip) attaches to it
    robot.attach(Joint(TIP_JOINT, "fixed", parent, TIP_LINK, (h, 0.0, 0.0)), Link(TIP_LINK))
    return robot.links, robot.joints


def robot_description(params: ArmParameters | None = None, base_link: str = BASE_LINK,
                      hub_joint: str = HUB_JOINT) -> str:
    """The URDF of the arm with ``params`` (default: the core defaults), as text.

    Parameters
    ----------
    params : ArmParameters, optional
        Model parameters: ``beam.length``, ``beam.segments``, ``beam.hub_radius`` and
        ``beam.mass_per_length`` shape the model.
    base_link, hub_joint : str, optional
        Names of the fixed frame and of the hub joint (the simulator's ``frame_id`` and
        ``joint_name``).
    """
    links, joints = robot_elements(params, base_link, hub_joint)
    lines = ['<?xml version="1.0"?>',
             "<!-- Generated by viscobeam_ros.io.urdf from the model parameters; virtual "
             "joint angles on beam/joint_states (docs/simulator.md). -->",
             f"<robot name={quoteattr(ROBOT_NAME)}>",
             '  <material name="hub"><color rgba="0.5 0.5 0.5 1"/></material>',
             '  <material name="link"><color rgba="0.1 0.6 0.9 1"/></material>']
    for link in links:
        body = link.visual + link.inertial
        lines.append(f"  <link name={quoteattr(link.name)}>{body}</link>" if body
                     else f"  <link name={quoteattr(link.name)}/>")
    for joint in joints:
        parts = [f"  <joint name={quoteattr(joint.name)} type={quoteattr(joint.kind)}>",
                 f"<parent link={quoteattr(joint.parent)}/>",
                 f"<child link={quoteattr(joint.child)}/>",
                 f'<origin xyz="{_xyz(joint.xyz)}" rpy="0 0 0"/>']
        if joint.kind != "fixed":
            parts.append('<axis xyz="0 0 1"/>')
        if joint.limits is not None:
            parts.append(f'<limit lower="{_num(joint.limits[0])}" '
                         f'upper="{_num(joint.limits[1])}" effort="0" velocity="0"/>')
        lines.append("".join(parts) + "</joint>")
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def virtual_joint_names(segments: int) -> list[str]:
    """Names of the virtual joints ``beam_joint_0 .. beam_joint_{n-1}``."""
    return [BEAM_JOINT.format(j) for j in range(segments)]


def virtual_joints(w: np.ndarray, wdot: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Angles (rad) and rates (rad/s) of the virtual joints for nodal deflections ``w``.

    Parameters
    ----------
    w, wdot : ndarray, shape (n,)
        Deflections (m) and their rates (m/s) of nodes 1..n (node 0, the clamped root, is 0).
    h : float
        Node spacing ``L / n``, m.

    Returns
    -------
    angles, rates : ndarray, shape (n,)
        Joint ``j`` turns link ``j`` (node ``j`` to ``j + 1``) relative to link ``j - 1`` (the
        hub for ``j = 0``) so that link ``j`` points along the chord: its absolute angle in the
        hub frame is ``asin((w_{j+1} - w_j) / h)``.  A chain of rigid links of length ``h``
        then ends at ``w_n`` across the undeformed link and ``sum(sqrt(h^2 - dw^2))`` along it
        (an inextensible link's foreshortening).
    """
    w = np.asarray(w, dtype=float)
    wdot = np.asarray(wdot, dtype=float)
    if w.shape != wdot.shape:
        raise ValueError(f"w and wdot differ in shape: {w.shape} and {wdot.shape}")
    nodes = np.concatenate(([0.0], w))
    rates = np.concatenate(([0.0], wdot))
    slope = np.clip(np.diff(nodes) / h, -1.0, 1.0)
    absolute = np.arcsin(slope)
    cosine = np.sqrt(1.0 - slope * slope)
    with np.errstate(divide="ignore", invalid="ignore"):
        absolute_rate = np.where(cosine > 0.0, np.diff(rates) / (h * cosine), 0.0)
    return np.diff(absolute, prepend=0.0), np.diff(absolute_rate, prepend=0.0)


def chord_deflections(angles: np.ndarray, h: float) -> np.ndarray:
    """Nodal deflections (m) of the virtual joints' ``angles`` (rad): the inverse of
    :func:`virtual_joints`, root included.

    Link ``j``'s absolute angle is the sum of joints ``0 .. j``; node ``j + 1`` lies
    ``h sin`` of it across from node ``j``, node 0 (the clamped root) at 0.

    Parameters
    ----------
    angles : ndarray, shape (n,)
        Joint angles ``beam_joint_0 .. beam_joint_{n-1}``, rad.
    h : float
        Node spacing ``L / n``, m.

    Returns
    -------
    ndarray, shape (n + 1,)
        Deflections of nodes ``0 .. n``, m (the first is 0).
    """
    absolute = np.cumsum(np.asarray(angles, dtype=float))
    return np.concatenate(([0.0], np.cumsum(h * np.sin(absolute))))


def main(argv: list[str] | None = None) -> int:
    """Print the URDF of the defaults, or of ``--config FILE``."""
    from .config import load_config
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", metavar="FILE", help="model config (default: defaults)")
    args = parser.parse_args(argv)
    try:
        params = load_config(args.config) if args.config else None
    except (ParameterError, ConfigError) as exc:
        print(f"urdf: error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(robot_description(params))
    return 0


if __name__ == "__main__":
    sys.exit(main())
