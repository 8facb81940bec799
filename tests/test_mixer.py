"""The airframe's mixer G (quadsim/sim/mixer.py) against eq. (4), MuJoCo's own actuator forces and statics.

The independent answers: the paper's G_m written from (4) and docs/decisions.md E1 by hand; the
generalised force MuJoCo's site actuators put on the free joint for a unit command
(``qfrc_actuator`` after ``mj_forward``, gravity irrelevant), which never goes through the
mixer's code; hand arithmetic for the X frame's hover and feasibility margin.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
from quadsim.controllers.allocation import G_M, G_M_INV, allocate, mixer_inverse, virtual_inputs
from quadsim.controllers.fault_allocation import hover_margin

from quadsim.sim.airframe import Airframe
from quadsim.sim.plants.base import TeamState
from quadsim.sim.plants.paper_plant import PaperPlant

REPO = Path(__file__).resolve().parent.parent
PAPER = REPO / "models" / "paper_quad" / "paper_quad.xml"
F450 = REPO / "models" / "f450" / "f450.xml"

#: eq. (4) with E1, by hand: u_φ = ω2² − ω4², u_θ = ω1² − ω3², u_ψ = ω1² − ω2² + ω3² − ω4², u_z = Σ ω²
EQ4 = np.array([[0.0, 1, 0, -1], [1, 0, -1, 0], [1, -1, 1, -1], [1, 1, 1, 1]])
S = 1 / np.sqrt(2)
#: PX4's quad X (models/f450/README.md): 1 front right, 2 rear left (counter-clockwise: drag −z),
#: 3 front left, 4 rear right (clockwise: +z); roll y / l, pitch −x / l, l = 0.225 m
G_X = np.array([[-S, S, S, -S], [-S, S, -S, S], [-1.0, -1, 1, 1], [1.0, 1, 1, 1]])


def _variant(tmp_path, name: str, sites: list, yaw_signs: list | None = None, com=None, gear_xyz=None) -> Path:
    """models/f450/f450.xml with other rotor sites (and drag signs, centre of mass, thrust axis)."""
    tree = ET.parse(F450)
    root = tree.getroot()
    for site in root.iter("site"):
        if site.get("name", "").startswith("rotor"):
            site.set("pos", " ".join(str(x) for x in sites[int(site.get("name")[-1]) - 1]))
    for act in root.iter("general"):
        if act.get("name", "").startswith("thrust"):
            k = int(act.get("name")[-1]) - 1
            gear = [float(x) for x in act.get("gear").split()]
            if yaw_signs is not None:
                gear[5] = yaw_signs[k] * abs(gear[5])
            if gear_xyz is not None:
                gear[:3] = gear_xyz
            act.set("gear", " ".join(repr(x) for x in gear))
    if com is not None:
        root.find(".//inertial").set("pos", " ".join(str(x) for x in com))
    path = tmp_path / f"{name}.xml"
    tree.write(path)
    return path


def _plus_f450(tmp_path) -> Path:
    """The F450 as this project flew it before: the "+" layout of E1 (rotor 1 on −x, ...; drag +, −, +, −)."""
    sites = [[-0.225, 0, 0.03], [0, 0.225, 0.03], [0.225, 0, 0.03], [0, -0.225, 0.03]]
    return _variant(tmp_path, "plus_f450", sites, yaw_signs=[1, -1, 1, -1])


def _h_frame(tmp_path) -> Path:
    """An H frame with unequal arms and its centre of mass off the geometric centre: any layout."""
    sites = [[0.2, -0.12, 0.03], [-0.18, 0.12, 0.03], [0.2, 0.12, 0.03], [-0.18, -0.12, 0.03]]
    return _variant(tmp_path, "h_frame", sites, com=[0.01, -0.005, -0.02])


def test_the_plus_layouts_give_the_papers_G_m_exactly(tmp_path):
    """The paper airframe and the F450 in "+" both give eq. (4) to the bit, and G_M is (4) as printed."""
    np.testing.assert_array_equal(G_M, EQ4)
    for path in (PAPER, _plus_f450(tmp_path)):
        G = Airframe.from_mjcf(path).mixer
        assert np.array_equal(G, EQ4) and not np.signbit(G).any(where=G == 0)  # no −0.0 either
        assert mixer_inverse(G) is G_M_INV  # the controller's G⁻¹ is the paper's, the same numbers


def test_the_f450_x_mixer_is_px4s_quad_x():
    np.testing.assert_allclose(Airframe.from_mjcf(F450).mixer, G_X, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("which", ["paper", "f450", "plus_f450", "h_frame"])
def test_the_mixer_is_mujocos_moment_per_unit_command(tmp_path, which):
    """diag(k l, k l, l_τ, k) G e_r = MuJoCo's wrench about the centre of mass for a unit command on rotor r.

    ``qfrc_actuator`` of the free joint at rest is the force (world = body axes) and the torque about
    the body's origin; about the centre of mass c it is ``τ − c × F``.  Round-off only: 1e-12 of k l.
    """
    path = {"paper": lambda: PAPER, "f450": lambda: F450, "plus_f450": lambda: _plus_f450(tmp_path), "h_frame": lambda: _h_frame(tmp_path)}[
        which
    ]()
    airframe = Airframe.from_mjcf(path)
    model = mujoco.MjModel.from_xml_path(str(path))
    com = model.body_ipos[model.body("quad").id]
    k, arm, l_tau = airframe.thrust_coeff, airframe.arm, airframe.yaw_coeff
    physical = np.diag([k * arm, k * arm, l_tau, k]) @ airframe.mixer
    for r in range(4):
        data = mujoco.MjData(model)
        data.ctrl[r] = 1.0
        mujoco.mj_forward(model, data)
        force, torque = data.qfrc_actuator[:3], data.qfrc_actuator[3:6] - np.cross(com, data.qfrc_actuator[:3])
        np.testing.assert_allclose(force[:2], 0.0, atol=1e-12 * k)
        np.testing.assert_allclose(physical[:, r], [*torque, force[2]], rtol=1e-12, atol=1e-12 * k * arm)
    if which == "h_frame":  # unequal arms: the mean distance of the rotor axes from the centre of mass
        xy = np.array([[0.2, -0.12], [-0.18, 0.12], [0.2, 0.12], [-0.18, -0.12]]) - com[:2]
        assert arm == pytest.approx(np.hypot(xy[:, 0], xy[:, 1]).mean(), rel=1e-12)


def test_allocation_inverts_the_mixer():
    """ω² = G⁻¹ v then G ω² = v, for the X mixer and the paper's; the X mixer's inverse by hand."""
    rng = np.random.default_rng(0)
    u_tau, u_z = rng.normal(size=(50, 3)), rng.uniform(5, 20, 50)
    for G in (Airframe.from_mjcf(F450).mixer, G_M):
        np.testing.assert_allclose(virtual_inputs(allocate(u_tau, u_z, G), G), np.column_stack([u_tau, u_z]), atol=1e-12)
    # G_X has orthogonal rows of squared norms 2, 2, 4, 4: G⁻¹ = G_Xᵀ diag(1/2, 1/2, 1/4, 1/4)
    np.testing.assert_allclose(mixer_inverse(Airframe.from_mjcf(F450).mixer), G_X.T / [2, 2, 4, 4], atol=1e-15)
    np.testing.assert_array_equal(allocate(u_tau, u_z), allocate(u_tau, u_z, G_M))  # the default is G_M


def test_x_frame_hover_is_statics():
    """G⁻¹ [0, 0, 0, m g / k] gives each rotor m g / (4 k) = 3.4335 N; 4 k of that is m g; MuJoCo holds still."""
    airframe = Airframe.from_mjcf(F450)
    mass, g = 1.4, 9.81  # models/f450/README.md
    hover = allocate(np.zeros((1, 3)), np.array([airframe.hover_command]), airframe.mixer)[0]
    np.testing.assert_allclose(hover, mass * g / 4, rtol=1e-12)
    assert 4 * airframe.thrust_coeff * hover.mean() == pytest.approx(mass * g, rel=1e-12)
    model = mujoco.MjModel.from_xml_path(str(F450))
    data = mujoco.MjData(model)
    data.ctrl[:] = hover
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qacc, 0.0, atol=1e-9)  # round-off of 1e-15; 1e-9 catches a 9th-digit slip


def test_the_feasibility_margin_uses_the_x_mixer():
    """Each X rotor's torque row of G⁻¹ has ℓ1 norm √2/4 + √2/4 + 1/4; healthy hover at 3.4335 N with slack
    3.4335 N (range 0 … 6.867 N): margin 3.4335 / (√2/2 + 1/4) = 3.587 (G_m's rows would give 3.4335 / 0.75)."""
    airframe = Airframe.from_mjcf(F450)
    lo, hi = airframe.command_range
    m = hover_margin(np.ones(4), lo, hi, airframe.hover_command, G=airframe.mixer)
    assert m.margin == pytest.approx(3.4335 / (np.sqrt(2) / 2 + 0.25), rel=1e-9)


def test_the_paper_plant_flies_the_x_mixer():
    """The paper plant on the X airframe: a roll command G⁻¹ [u, 0, 0, u_h] gives Θ̈ = (b_τ u, 0, 0) from rest,
    and so does MuJoCo to within the F450's products of inertia (first order: J_xz / J_zz · b_φ u = 0.2 %
    of the roll acceleration into yaw)."""
    airframe = Airframe.from_mjcf(F450)
    u = 0.3
    cmd = allocate(np.array([[u, 0.0, 0.0]]), np.array([airframe.hover_command]), airframe.mixer)
    plant = PaperPlant(1, airframe, 1e-4)
    z = np.zeros((1, 3))
    plant.reset(TeamState(np.array([[0.0, 0.0, 1.0]]), z.copy(), z.copy(), z.copy()))
    plant.step(cmd, 1)
    np.testing.assert_allclose(plant.measure().euler_rate[0] / 1e-4, [airframe.b_tau[0] * u, 0, 0], rtol=1e-6, atol=1e-9)
    model = mujoco.MjModel.from_xml_path(str(F450))
    data = mujoco.MjData(model)
    data.ctrl[:] = cmd[0]
    mujoco.mj_forward(model, data)
    roll = airframe.b_tau[0] * u
    np.testing.assert_allclose(data.qacc[3:], [roll, 0, 0], atol=0.01 * roll)


def test_layouts_the_mixer_refuses(tmp_path):
    """Four rotors on one line cannot pitch (G singular); a tilted thrust is not eq. (5)'s."""
    line = [[0.2, 0, 0.03], [-0.2, 0, 0.03], [0.1, 0, 0.03], [-0.1, 0, 0.03]]
    with pytest.raises(ValueError, match="independently"):
        Airframe.from_mjcf(_variant(tmp_path, "line", line))
    x = [[0.159, -0.159, 0.03], [-0.159, 0.159, 0.03], [0.159, 0.159, 0.03], [-0.159, -0.159, 0.03]]
    with pytest.raises(ValueError, match="body \\+z"):
        Airframe.from_mjcf(_variant(tmp_path, "tilted", x, gear_xyz=[0.1, 0.0, 1.0]))
