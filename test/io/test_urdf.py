"""The URDF generator (:mod:`viscobeam_ros.io.urdf`), read back with ROS's own parser.

``urdf_parser_py`` (urdfdom-py) parses the text; the chain is then walked from the joint
origins it reports, independently of the generator's code.
"""

from pathlib import Path

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from viscobeam_ros.io.config import load_config
from viscobeam_ros.io.urdf import (BEAM_JOINT, chord_deflections, robot_description,
                                   virtual_joints)
from viscobeam_ros.model.parameters import ArmParameters

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "urdf" / "viscobeam_arm.urdf"


def chain_tip(robot, theta: float, angles, hub: str = "hub_joint") -> np.ndarray:
    """Tip of the chain in the base frame from the parsed URDF's joint origins (planar)."""
    position, heading = np.zeros(2), 0.0
    values = {hub: theta, **{BEAM_JOINT.format(j): a for j, a in enumerate(angles)}}
    for name in robot.get_chain(robot.get_root(), "beam_tip", links=False):
        joint = robot.joint_map[name]
        ox, oy, _ = joint.origin.xyz
        position = position + np.array([np.cos(heading) * ox - np.sin(heading) * oy,
                                        np.sin(heading) * ox + np.cos(heading) * oy])
        if joint.type != "fixed":
            assert list(joint.axis) == [0, 0, 1]
            heading += values[name]
    return position


def test_shipped_urdf_is_the_default_configs():
    assert SHIPPED.read_text(encoding="utf-8") == robot_description(), \
        "urdf/ drifted: ./dev docs urdf"


@pytest.mark.parametrize("config", [None, ROOT / "config" / "soft_arm.yaml"])
def test_urdf_parses_and_describes_the_link(config):
    params = load_config(config) if config else ArmParameters()
    beam = params.beam
    robot = URDF.from_xml_string(robot_description(params, "world", "shoulder"))
    assert robot.get_root() == "world"
    chain = robot.get_chain("world", "beam_tip", links=False)
    assert chain[0] == "shoulder" and robot.joint_map["shoulder"].type == "continuous"
    virtual = chain[1:-1]
    assert virtual == [BEAM_JOINT.format(j) for j in range(beam.segments)]
    assert all(robot.joint_map[j].type == "revolute" for j in virtual)
    assert robot.joint_map[virtual[0]].origin.xyz == pytest.approx([beam.hub_radius, 0, 0])
    for name in virtual[1:] + [chain[-1]]:
        assert robot.joint_map[name].origin.xyz == pytest.approx([beam.step, 0, 0])
    mass = sum(link.inertial.mass for link in robot.links if link.inertial is not None)
    assert mass == pytest.approx(beam.mass_per_length * beam.length)
    # straight: the tip at r + L on the x axis of the hub
    assert chain_tip(robot, 0.0, np.zeros(beam.segments), "shoulder") == pytest.approx(
        [beam.hub_radius + beam.length, 0.0])


def test_virtual_joints_of_a_tilted_straight_link():
    """w_i = s x_i along the link: every chord has the slope s, so only the root joint turns
    (by asin(s)), and the chain ends at w_n across the link."""
    h, n, s = 0.1, 6, 0.2
    w = s * h * np.arange(1, n + 1)
    angles, rates = virtual_joints(w, np.zeros(n), h)
    assert angles == pytest.approx([np.arcsin(s)] + [0.0] * (n - 1), abs=1e-15)
    assert rates == pytest.approx(np.zeros(n))


def test_chord_deflections_are_the_nodes_the_angles_came_from():
    """The inverse: a tilted straight link from its one root angle (closed form w_i = s x_i),
    and any profile back from its angles to the rounding of asin/sin and the sums (1e-15 m
    on nodes of up to 0.1 m: a few ulps of each chord summed over 8 of them)."""
    h, n, s = 0.1, 6, 0.2
    tilted = chord_deflections(np.r_[np.arcsin(s), np.zeros(n - 1)], h)
    assert tilted == pytest.approx(s * h * np.arange(n + 1), abs=1e-15)
    w = np.array([0.002, 0.009, 0.02, 0.034, 0.05, 0.064, 0.081, 0.1])
    angles, _ = virtual_joints(w, np.zeros(w.size), h)
    back = chord_deflections(angles, h)
    assert back[0] == 0.0 and back[1:] == pytest.approx(w, rel=0, abs=1e-15)


def test_virtual_joint_rates_are_the_derivatives_of_the_angles():
    """Closed form against a central difference in time (error O(dt^2): 1e-9 at dt = 1e-5)."""
    h = 0.1
    w0 = np.array([0.002, 0.009, 0.02, 0.034, 0.05])
    wd = np.array([0.1, 0.3, 0.55, 0.8, 1.1])
    dt = 1e-5
    _, rates = virtual_joints(w0, wd, h)
    ahead, _ = virtual_joints(w0 + dt * wd, wd, h)
    behind, _ = virtual_joints(w0 - dt * wd, wd, h)
    assert rates == pytest.approx((ahead - behind) / (2 * dt), rel=1e-7, abs=1e-9)


def test_chain_tip_has_the_tip_deflection_and_the_inextensible_length():
    """For any shape, the chain of the URDF with the virtual angles ends at w_n across the
    hub frame and at r + sum(sqrt(h^2 - dw^2)) along it."""
    params = load_config(ROOT / "config" / "soft_arm.yaml")
    beam = params.beam
    robot = URDF.from_xml_string(robot_description(params))
    x = np.arange(1, beam.segments + 1) * beam.step
    w = 0.06 * (x / beam.length) ** 2 * (3 - x / beam.length) / 2  # a static tip-load shape
    angles, _ = virtual_joints(w, np.zeros_like(w), beam.step)
    theta = 0.7
    tip = chain_tip(robot, theta, angles)
    along = beam.hub_radius + np.sum(np.sqrt(beam.step ** 2 - np.diff(w, prepend=0.0) ** 2))
    c, s = np.cos(theta), np.sin(theta)
    expected = np.array([c * along - s * w[-1], s * along + c * w[-1]])
    assert np.linalg.norm(tip - expected) <= 1e-9 * w[-1]
    # the foreshortening is second order: here 2.5 mm of a 60 mm deflection
    assert beam.hub_radius + beam.length - along == pytest.approx(0.0025, abs=0.0005)


def test_urdf_command_line(capsys):
    from viscobeam_ros.io.urdf import main
    assert main(["--config", str(ROOT / "config" / "soft_arm.yaml")]) == 0
    assert capsys.readouterr().out == robot_description(
        load_config(ROOT / "config" / "soft_arm.yaml"))
    assert main(["--config", "nope.yaml"]) == 2
    assert "nope.yaml" in capsys.readouterr().err
