"""Generate ``models/exo.xml`` from the anthropometric tables and the paper's masses.

Usage::

    .venv/bin/python models/build_exo.py            # rewrite models/exo.xml
    .venv/bin/python models/build_exo.py --check    # exit 1 if models/exo.xml differs from the generated text
    .venv/bin/python models/build_exo.py --report   # print mount geometry, lengths and moment arms

Every number that goes into the XML is defined here, next to its source, or in ``models/anthropometry.py`` (the
wearer) and ``models/exo_xml_text.py`` (the fixed settings, default classes and materials); see models/README.md.

* Wearer (``anthropometry.py``): D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (2009),
  Table 4.1 (segment mass fractions, COM fractions from the proximal end) and Fig. 4.1 (segment lengths / height H).
* Exoskeleton links: Table 1 of Borovin, Kostyuk, Seet (2004) ("paper"); hydraulics: its Table 2.
* Cylinder sizes: ``exo_mj.constants.CYLINDER_GEOMETRY``; lever arms: Table 3 (torque / force).

The mount points are solved here (``solve_mount``) so that the moment arm at the ``squat`` keyframe equals Table 3,
and the keyframes' root heights are solved with MuJoCo so that the feet rest on the floor.

``build_xml`` writes the pelvis and trunk, each leg and arm (with its cylinder ends), the tendons, motors and
sensors, and the keyframes, each in its own function; sizes that only draw are in LIMB_LINKS and JOINT_HARDWARE.
"""

import argparse
import math
import pathlib
import sys

import numpy as np
from scipy.optimize import brentq

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))  # anthropometry.py and exo_xml_text.py, also when this file is imported
from anthropometry import WEARER_HEIGHT, WEARER_MASS, WINTER_MASS_COM, Anthropometry  # noqa: E402
from exo_mj import constants as C  # noqa: E402
from exo_xml_text import (  # noqa: E402
    HEADER_COMMENT, ROUND, SETTINGS_DEFAULTS_ASSETS, MjcfLines, capsule, num, nums,
)

EXO_XML = HERE / "exo.xml"
DEG = math.pi / 180.0

# ---------------------------------------------------------------------------------------------------------------
# Exoskeleton links (paper Table 1; rotary actuators NOT used, wrist actuator left out) and hydraulics (Table 2)
# ---------------------------------------------------------------------------------------------------------------
# kg per side; Table 1 calls the shank "calf"
EXO_LINK_MASS = {"upper_arm": 4.29, "forearm": 2.16, "hand": 3.00, "thigh": 4.67, "shank": 4.39, "foot": 2.50}
BACK_BRACKET_MASS = 5.61  # "supporting bracket at back"
BACK_COMPONENTS_MASS = 20.00  # "components at back"
CYLINDER_MASS = {"knee": 2.02, "hip": 2.06, "ankle": 1.71, "shoulder": 1.91, "elbow": 2.132}
VALVE_MANIFOLD_MASS = 2.64  # servo valve + manifold, each cylinder
PUMP_MASS = 8.0
TANK_MASS = 10.0

# Default payload (kg, split between the two hands). Chosen with ``--report`` so that the static knee torque at
# ``squat`` (exo_mj.body.static_joint_torques) is the paper's 370.1 N m within a few per cent.
DEFAULT_PAYLOAD = 30.0

# ---------------------------------------------------------------------------------------------------------------
# Joints: sagittal hinges. ``axis`` gives the sign convention of docs/sources.md#sign-conventions (flexion / dorsiflexion +).
# With x forward and z up, a rotation about -y turns a hanging segment forward.
# ---------------------------------------------------------------------------------------------------------------
JOINT_AXIS = {"hip": -1, "knee": +1, "ankle": -1, "shoulder": -1, "elbow": -1}  # sign of the y axis
JOINT_RANGE_DEG = {  # physiological ranges (Winter; Kapandji); cylinder strokes bind earlier, see README
    "hip": (-20.0, 125.0),
    "knee": (-3.0, 135.0),
    "ankle": (-40.0, 25.0),
    "shoulder": (-50.0, 170.0),
    "elbow": (-3.0, 145.0),
}

# Keyframes (joint angles in degrees). squat: the paper's mode-1 start (knee 90, thigh horizontal, shank vertical,
# foot flat -> ankle 0); the trunk leans forward by SQUAT_TRUNK_LEAN, so hip = 90 + lean.
SQUAT_TRUNK_LEAN = 30.0  # deg; 120 deg hip flexion is the most the 0.24 m hip stroke covers (see README)
KEYFRAME_DEG = {
    "squat": dict(root_pitch=SQUAT_TRUNK_LEAN, hip=90.0 + SQUAT_TRUNK_LEAN, knee=90.0, ankle=0.0, shoulder=0.0,
                  elbow=0.0),
    "standing": dict(root_pitch=0.0, hip=0.0, knee=0.0, ankle=0.0, shoulder=0.0, elbow=0.0),
    # docs/sources.md#walking-key-points at 0 % (left, heel strike) and 50 % (right); arms swing opposite to the legs.
    "walk_start": dict(root_pitch=0.0, left_hip=25.0, left_knee=3.0, left_ankle=0.0, right_hip=-10.0,
                       right_knee=10.0, right_ankle=8.0, left_shoulder=-15.0, left_elbow=20.0,
                       right_shoulder=15.0, right_elbow=25.0),
}

# Joint angle ranges (deg) over which each cylinder must stay inside its stroke: stand-up path squat -> standing
# plus arm raise (shoulder 0 -> 90, elbow 0 -> 30) and the walking table (docs/sources.md#walking-key-points, arms ±25 / 10-40).
GAIT_RANGE_DEG = {
    "hip": (-10.0, 90.0 + SQUAT_TRUNK_LEAN),
    "knee": (0.0, 90.0),
    "ankle": (-18.0, 9.0),
    "shoulder": (-25.0, 90.0),
    "elbow": (0.0, 40.0),
}

# ---------------------------------------------------------------------------------------------------------------
# Cylinder mounts. In the sagittal plane (x, z) of the joint, one mount sits at distance ``long_arm`` along the
# direction ``long_dir`` (deg from +x towards +z, at q = 0) on link ``long_on``; the other at ``lever`` on the other
# link, its direction solved so that |dL/dq| at the squat angle equals Table 3. ``sign`` = sign of dL/dq: chosen so
# that the cylinder PUSHES (cap side, the stronger side) against the static load of the squat / arm raise.
# ``psi_guess`` picks the branch (angle between the two mount vectors at squat, rad). ``base_on``: barrel link.
# ---------------------------------------------------------------------------------------------------------------
MOUNTS = {
    # anterior hip strut: pelvis lever above the hip, rod eye on the front of the distal thigh
    "hip": dict(long_on="child", long_arm=0.445, long_dir=-80.0, lever=0.13, sign=-1, psi_guess=0.65,
                base_on="child"),
    # posterior knee strut: barrel on the back of the thigh, rod on a lever behind the calf
    "knee": dict(long_on="parent", long_arm=0.415, long_dir=97.0, lever=0.14, sign=-1, psi_guess=0.80,
                 base_on="parent"),
    # posterior ankle strut (Achilles side): barrel on the back of the shank, rod on a heel spur
    "ankle": dict(long_on="parent", long_arm=0.285, long_dir=97.0, lever=0.13, sign=+1, psi_guess=1.40,
                  base_on="parent"),
    # shoulder: barrel on the back frame below the shoulder, rod on a lever on the upper arm
    "shoulder": dict(long_on="parent", long_arm=0.335, long_dir=-100.0, lever=0.08, sign=+1, psi_guess=0.86,
                     base_on="parent"),
    # triceps-side elbow strut: barrel along the back of the upper arm, rod on an olecranon lever
    "elbow": dict(long_on="parent", long_arm=0.30, long_dir=97.0, lever=0.08, sign=+1, psi_guess=0.83,
                  base_on="parent"),
}
CYL_PLANE_OFFSET = {"hip": 0.13, "knee": 0.13, "ankle": 0.11, "shoulder": 0.10, "elbow": 0.09}  # m, lateral

# ---------------------------------------------------------------------------------------------------------------
# Drawing sizes (m). Not from a source: chosen to look like the device. They set the shapes (and so, through
# MuJoCo, the inertias), never a mass or a COM.
# ---------------------------------------------------------------------------------------------------------------
# Limb links: a Winter capsule (wearer, ``radius``) beside a Table-1 lateral bar (exo: half-sizes in x and y, the
# z half-size is half the link; ``bar_offset`` from the mid-plane). ``joint``: the proximal joint.
LIMB_LINKS = {
    "thigh": dict(joint="hip", radius=0.07, wearer_class="wearer", bar_half_xy=(0.02, 0.01), bar_offset=0.09,
                  table1="link hip-knee {} kg, lateral bar"),
    "shank": dict(joint="knee", radius=0.05, wearer_class="wearer", bar_half_xy=(0.02, 0.01), bar_offset=0.09,
                  table1='link knee-ankle ("calf") {} kg'),
    "upper_arm": dict(joint="shoulder", radius=0.045, wearer_class="wearer", bar_half_xy=(0.018, 0.01),
                      bar_offset=0.065, table1="link shoulder-elbow {} kg"),
    "forearm": dict(joint="elbow", radius=0.035, wearer_class="skin", bar_half_xy=(0.015, 0.008), bar_offset=0.055,
                    table1="link elbow-wrist {} kg"),
}
# Joint hardware in the child link (massless): a disc along the axis from ``disc_y[0]`` to ``disc_y[1]`` off the
# mid-plane, and a lever from the axis to the cylinder's child-side mount (the hip's lever is on the pelvis).
JOINT_HARDWARE = {
    "hip": dict(disc_y=(0.07, 0.14), disc_radius=0.035),
    "knee": dict(disc_y=(0.06, 0.14), disc_radius=0.035, lever="knee_lever", lever_radius=0.012),
    "ankle": dict(disc_y=(0.055, 0.12), disc_radius=0.03, lever="heel_spur", lever_radius=0.012),
    "shoulder": dict(disc_y=(0.04, 0.11), disc_radius=0.035, lever="shoulder_lever", lever_radius=0.01),
    "elbow": dict(disc_y=(0.03, 0.10), disc_radius=0.03, lever="olecranon_lever", lever_radius=0.01),
}
SOLE_PLATE_THICKNESS = 0.012  # m; the Table-1 foot mass is drawn as this plate under the shoe


# ---------------------------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------------------------
def _moment_arm(a, b, psi):
    """|dL/dpsi| of L = sqrt(a^2 + b^2 - 2ab cos psi) (m)."""
    return a * b * math.sin(psi) / math.sqrt(a * a + b * b - 2 * a * b * math.cos(psi))


def solve_mount(joint_type):
    """Mount points of one cylinder in its two link frames, relative to the joint, in (x, z) (m).

    Returns (parent_xz, child_xz, psi_squat) with the moment arm at the squat angle equal to Table 3.
    """
    m = MOUNTS[joint_type]
    target = C.TABLE3_LEVER_ARM[joint_type]
    a, b = m["long_arm"], m["lever"]
    k = JOINT_AXIS[joint_type]  # polar angle of a child vector grows by -k * q ... see below
    # A child-frame vector at polar angle beta (from +x towards +z) is at beta - k*q in the parent frame, because a
    # rotation by q about (0, k, 0) turns +x towards -z for k = +1.
    grid = np.linspace(1e-3, math.pi - 1e-3, 2000)
    f = np.array([_moment_arm(a, b, p) for p in grid]) - target
    roots = [brentq(lambda p: _moment_arm(a, b, p) - target, grid[i], grid[i + 1])
             for i in np.nonzero(np.sign(f[:-1]) != np.sign(f[1:]))[0]]
    psi_s = min(roots, key=lambda p: abs(p - m["psi_guess"]))
    q_s = KEYFRAME_DEG["squat"][joint_type] * DEG
    # psi(q) = sigma * (alpha - beta + k q) is the angle between parent vector (alpha) and child vector; L grows with
    # psi in (0, pi), so dL/dq has the sign of d psi/dq = sigma * k.
    sigma = m["sign"] * k
    delta = sigma * psi_s - k * q_s  # alpha - beta
    if m["long_on"] == "parent":
        alpha = m["long_dir"] * DEG
        beta = alpha - delta
        pa, ca = a, b
    else:
        beta = m["long_dir"] * DEG
        alpha = beta + delta
        pa, ca = b, a
    parent = (pa * math.cos(alpha), pa * math.sin(alpha))
    child = (ca * math.cos(beta), ca * math.sin(beta))
    return parent, child, psi_s


def planar_length(joint_type, q):
    """Cylinder length (m) at joint angle(s) q (rad) from the planar mount geometry (cross-check of MuJoCo)."""
    (px, pz), (cx, cz), _ = solve_mount(joint_type)
    k = JOINT_AXIS[joint_type]
    q = np.asarray(q, dtype=float)
    c, s = np.cos(q), np.sin(q)
    # rotation by q about (0, k, 0): x' = x c + k z s, z' = -k x s + z c
    x = cx * c + k * cz * s
    z = -k * cx * s + cz * c
    return np.hypot(px - x, pz - z)


# ---------------------------------------------------------------------------------------------------------------
# XML writer
# ---------------------------------------------------------------------------------------------------------------
def _side_sign(side):
    """+1 for the left side (+y), -1 for the right."""
    return 1 if side == "left" else -1


def _segment_capsule(name, length, com_frac, radius, mass, y=0.0, cls="wearer"):
    """A capsule hanging down -z from the proximal joint, centred on the segment COM (so its COM is Winter's)."""
    zc = -com_frac * length
    half = min(com_frac, 1.0 - com_frac) * length - radius
    half = max(half, 0.25 * length)
    return capsule(name, (0, y, zc + half), (0, y, zc - half), radius, cls, f' mass="{num(mass)}"')


def build_xml(payload_kg=DEFAULT_PAYLOAD, keyframe_root=None):
    """The MJCF text of models/exo.xml; ``payload_kg``: total payload in the two hands (kg).

    ``keyframe_root``: {key: (root_x, root_z, root_pitch)} (m, m, rad) from :func:`solve_keyframes`; None: placeholders.
    """
    wearer = Anthropometry()
    mounts = {j: solve_mount(j) for j in MOUNTS}
    xml = MjcfLines()
    xml.add_text(HEADER_COMMENT.format(mass=num(WEARER_MASS), height=num(WEARER_HEIGHT)))
    xml.open('<mujoco model="exo">')
    xml.add_text(SETTINGS_DEFAULTS_ASSETS)
    xml.blank()
    _write_worldbody(xml, wearer, mounts, payload_kg)
    xml.blank()
    _write_cylinders(xml)
    xml.blank()
    _write_keyframes(xml, keyframe_root)
    xml.close("mujoco")
    return xml.text()


def _write_worldbody(xml, wearer, mounts, payload_kg):
    """The body tree: the pelvis (planar root) carrying the trunk, both legs and both arms."""
    xml.open('<worldbody>')
    xml.open(f'<body name="pelvis" childclass="exo" pos="0 0 {num(wearer.hip_height)}">')
    _write_pelvis_and_trunk(xml, wearer)
    for side in C.SIDES:
        _write_leg(xml, wearer, mounts, side)
    for side in C.SIDES:
        _write_arm(xml, wearer, mounts, side, payload_kg)
    xml.close()
    xml.close("worldbody")


def _write_pelvis_and_trunk(xml, wearer):
    """Root joints, Winter's trunk and head, the Table-1 back frame and the Table-2 power pack (m, kg).

    All in the pelvis frame, which sits on the hip joint axis; the trunk is rigid with the pelvis.
    """
    xml.add('<!-- planar root; body.load_model(free_root=True) swaps these for a free joint -->')
    xml.add('<joint name="root_x" type="slide" axis="1 0 0" damping="0" armature="0"/>')
    xml.add('<joint name="root_z" type="slide" axis="0 0 1" damping="0" armature="0"/>')
    xml.add('<joint name="root_pitch" type="hinge" axis="0 1 0" damping="0" armature="0"/>')
    xml.add('<site name="pelvis_origin" pos="0 0 0"/>')
    xml.add(capsule("pelvis_bar", (0, -wearer.hip_y - 0.09, 0), (0, wearer.hip_y + 0.09, 0), 0.025, "visual"))
    # trunk (Winter "trunk": greater trochanter -> glenohumeral, COM at 0.50) as an ellipsoid centred on its COM
    trunk_com_z = wearer.com_frac["trunk"] * wearer.trunk
    xml.open('<body name="trunk_wearer">')
    xml.add(f'<!-- Winter trunk {WINTER_MASS_COM["trunk"][0]} x {num(WEARER_MASS)} kg, COM 0.50 of hip->shoulder -->')
    trunk_size = nums(0.11, wearer.shoulder_y - 0.06, 0.5 * wearer.trunk + 0.03)
    xml.add(f'<geom name="trunk" class="wearer" type="ellipsoid" size="{trunk_size}" '
            f'pos="0 0 {num(trunk_com_z)}" mass="{num(wearer.mass["trunk"])}"/>')
    xml.close()
    xml.add(capsule("trunk_collision", (0, 0, 0.05), (0, 0, wearer.trunk - 0.05), 0.12, "collision"))
    head_pos = f'0.01 0 {num(wearer.head_com)}'
    xml.add(f'<geom name="head_collision" class="collision" type="sphere" size="0.105" pos="{head_pos}"/>')
    xml.open('<body name="head_wearer">')
    xml.add('<!-- Winter head and neck, COM at the ear canal (~0.935 H) -->')
    xml.add(f'<geom name="head" class="skin" type="sphere" size="0.105" pos="{head_pos}" '
            f'mass="{num(wearer.mass["head_neck"])}"/>')
    xml.add(capsule("neck", (0, 0, wearer.trunk - 0.02), (0, 0, wearer.head_com - 0.08), 0.045, "visual",
                    ' material="skin"'))
    xml.close()
    xml.open('<body name="back_frame_exo">')
    xml.add('<!-- Table 1: supporting bracket at back 5.61 kg, components at back 20 kg -->')
    xml.add(f'<geom name="back_bracket" class="exo_link" '
            f'size="0.015 {num(wearer.shoulder_y - 0.03)} {num(0.5 * wearer.trunk)}" '
            f'pos="-0.14 0 {num(0.5 * wearer.trunk)}" mass="{num(BACK_BRACKET_MASS)}"/>')
    xml.add(f'<geom name="back_components" class="exo_link" size="0.05 0.15 0.12" '
            f'pos="-0.2 0 {num(0.62 * wearer.trunk)}" mass="{num(BACK_COMPONENTS_MASS)}" material="valve"/>')
    xml.add(capsule("hip_frame", (-0.14, -wearer.hip_y - 0.13, 0.0), (-0.14, wearer.hip_y + 0.13, 0.0), 0.02,
                    "visual"))
    xml.close()
    xml.open('<body name="power_pack_hyd">')
    xml.add('<!-- Table 2: pump 8 kg inside the tank 10 kg, low on the back frame -->')
    pack_pos = f'-0.23 0 {num(0.22 * wearer.trunk)}'
    xml.add(f'<geom name="tank" class="hyd_part" type="box" size="0.07 0.13 0.10" pos="{pack_pos}" '
            f'mass="{num(TANK_MASS)}" material="power_pack"/>')
    xml.add(f'<geom name="pump" class="hyd_part" type="cylinder" size="0.05 0.06" pos="{pack_pos}" '
            f'mass="{num(PUMP_MASS)}" material="valve"/>')
    xml.close()


def _write_cylinder_end(xml, mounts, side, joint_type, end, joint_xz=(0.0, 0.0), joint_y=0.0):
    """The mount site and the lumped Table-2 mass at one end (``"parent"`` or ``"child"`` link) of a cylinder.

    In the frame of the link being written, where the cylinder's joint sits at (x, z) = ``joint_xz``, y = ``joint_y``
    (m): the pelvis holds the hips and shoulders off its centre line, a link its distal joint at (0, -length). The
    barrel end also carries the servo valve and manifold.
    """
    sgn = _side_sign(side)
    parent_xz, child_xz, _ = mounts[joint_type]
    mount_xz = parent_xz if end == "parent" else child_xz
    x = joint_xz[0] + mount_xz[0]
    z = joint_xz[1] + mount_xz[1]
    y = sgn * CYL_PLANE_OFFSET[joint_type] + joint_y
    pos = nums(x, y, z)
    name = f"{side}_{joint_type}_cyl"
    half = 0.5 * CYLINDER_MASS[joint_type]
    if MOUNTS[joint_type]["base_on"] == end:
        xml.add(f'<site name="{name}_base" class="cyl_mount" pos="{pos}"/>')
        xml.open(f'<body name="{name}_barrel_hyd" pos="{pos}">')
        xml.add(f'<!-- Table 2: half the {joint_type} cylinder ({num(half)} kg) + servo valve and manifold, lumped '
                'at the barrel mount -->')
        xml.add(f'<geom name="{name}_barrel_end" class="hyd_part" type="sphere" size="0.025" mass="{num(half)}"/>')
        xml.add(f'<geom name="{side}_{joint_type}_valve" class="hyd_part" type="box" size="0.04 0.023 0.04" '
                f'pos="0 {num(sgn * 0.05)} 0" mass="{num(VALVE_MANIFOLD_MASS)}" material="valve"/>')
    else:
        xml.add(f'<site name="{name}_rod" class="cyl_mount" pos="{pos}"/>')
        xml.open(f'<body name="{name}_rod_hyd" pos="{pos}">')
        xml.add(f'<!-- Table 2: half the {joint_type} cylinder ({num(half)} kg), lumped at the rod eye -->')
        xml.add(f'<geom name="{name}_rod_end" class="hyd_part" type="sphere" size="0.018" mass="{num(half)}" '
                'material="metal"/>')
    xml.close()


def _open_limb_link(xml, wearer, side, link, pos):
    """Open a limb link's body at ``pos`` (m, parent frame) with its joint, Winter capsule and Table-1 bar."""
    look = LIMB_LINKS[link]
    length = getattr(wearer, link)
    exo_mass = EXO_LINK_MASS[link]
    _open_jointed_body(xml, side, link, look["joint"], pos)
    xml.open(f'<body name="{side}_{link}_wearer">')
    xml.add(_segment_capsule(f"{side}_{link}", length, wearer.com_frac[link], look["radius"], wearer.mass[link],
                             cls=look["wearer_class"]))
    xml.close()
    xml.open(f'<body name="{side}_{link}_exo">')
    xml.add(f'<!-- Table 1: {look["table1"].format(exo_mass)} -->')
    xml.add(f'<geom name="{side}_{link}_bar" class="exo_link" size="{nums(*look["bar_half_xy"], 0.5 * length)}" '
            f'pos="{nums(0, _side_sign(side) * look["bar_offset"], -0.5 * length)}" mass="{num(exo_mass)}"/>')
    xml.close()


def _open_jointed_body(xml, side, link, joint_type, pos):
    """Open the massless body of ``link`` at ``pos`` (m, parent frame) and add its hinge (range in rad)."""
    lo, hi = JOINT_RANGE_DEG[joint_type]
    xml.open(f'<body name="{side}_{link}" pos="{nums(*pos)}">')
    xml.add(f'<joint name="{side}_{joint_type}" axis="0 {JOINT_AXIS[joint_type]} 0" '
            f'range="{nums(lo * DEG, hi * DEG)}"/>')


def _write_joint_hardware(xml, mounts, side, joint_type):
    """The joint's disc and the lever out to the cylinder's child-side mount (drawing only, massless)."""
    sgn = _side_sign(side)
    hardware = JOINT_HARDWARE[joint_type]
    disc_from, disc_to = hardware["disc_y"]
    xml.add(capsule(f"{side}_{joint_type}_disc", (0, sgn * disc_from, 0), (0, sgn * disc_to, 0),
                    hardware["disc_radius"], "visual"))
    if "lever" in hardware:
        y = sgn * CYL_PLANE_OFFSET[joint_type]  # the lever lies in the cylinder's plane
        mount_x, mount_z = mounts[joint_type][1]
        xml.add(capsule(f"{side}_{hardware['lever']}", (0, y, 0), (mount_x, y, mount_z), hardware["lever_radius"],
                        "visual"))


def _write_leg(xml, wearer, mounts, side):
    """One leg: the hip cylinder's pelvis end and lever, then thigh, shank and foot (m, kg)."""
    sgn = _side_sign(side)
    hip_y = sgn * wearer.hip_y
    xml.add(f'<!-- {side} leg -->')
    _write_cylinder_end(xml, mounts, side, "hip", "parent", joint_y=hip_y)
    # the hip's lever is the pelvis-side mount (the long arm runs down the thigh)
    hip_lever_tip = (mounts["hip"][0][0], hip_y + sgn * CYL_PLANE_OFFSET["hip"], mounts["hip"][0][1])
    xml.add(capsule(f"{side}_hip_lever", (0, hip_y + sgn * 0.08, 0), hip_lever_tip, 0.012, "visual"))
    _open_limb_link(xml, wearer, side, "thigh", (0, hip_y, 0))
    xml.add(capsule(f"{side}_thigh_collision", (0, 0, -0.1), (0, 0, -wearer.thigh), 0.06, "collision"))
    _write_joint_hardware(xml, mounts, side, "hip")
    _write_cylinder_end(xml, mounts, side, "hip", "child")
    _write_cylinder_end(xml, mounts, side, "knee", "parent", (0.0, -wearer.thigh))
    _open_limb_link(xml, wearer, side, "shank", (0, 0, -wearer.thigh))
    xml.add(capsule(f"{side}_shank_collision", (0, 0, 0), (0, 0, -wearer.shank + 0.08), 0.05, "collision"))
    _write_joint_hardware(xml, mounts, side, "knee")
    _write_cylinder_end(xml, mounts, side, "knee", "child")
    _write_cylinder_end(xml, mounts, side, "ankle", "parent", (0.0, -wearer.shank))
    _write_foot(xml, wearer, mounts, side)
    xml.close()  # shank
    xml.close()  # thigh


def _write_foot(xml, wearer, mounts, side):
    """The foot below the ankle: Winter's foot box, the Table-1 sole plate and its collision box (m, kg)."""
    _open_jointed_body(xml, side, "foot", "ankle", (0, 0, -wearer.shank))
    foot_x = wearer.foot_com_x  # foot box centre = Winter COM (see anthropometry.ANKLE_FROM_HEEL)
    xml.open(f'<body name="{side}_foot_wearer">')
    foot_size = nums(0.5 * wearer.foot_length, 0.5 * wearer.foot_width, 0.5 * wearer.ankle_height)
    xml.add(f'<geom name="{side}_foot" class="wearer" type="box" size="{foot_size}" '
            f'pos="{nums(foot_x, 0, -0.5 * wearer.ankle_height)}" mass="{num(wearer.mass["foot"])}" '
            'material="fabric"/>')
    xml.close()
    plate = SOLE_PLATE_THICKNESS
    plate_pos = nums(foot_x, 0, -wearer.ankle_height - 0.5 * plate)
    # the plate, and so the collision box, overhangs the foot by 1 cm all round
    plate_size = nums(0.5 * wearer.foot_length + 0.01, 0.5 * wearer.foot_width + 0.01, 0.5 * plate)
    xml.open(f'<body name="{side}_foot_exo">')
    xml.add(f'<!-- Table 1: foot {EXO_LINK_MASS["foot"]} kg, as the sole plate (12 mm) -->')
    xml.add(f'<geom name="{side}_sole_plate" class="exo_link" size="{plate_size}" pos="{plate_pos}" '
            f'mass="{num(EXO_LINK_MASS["foot"])}"/>')
    xml.close()
    xml.add(f'<geom name="{side}_foot_collision" class="collision" type="box" size="{plate_size}" '
            f'pos="{plate_pos}"/>')
    xml.add(f'<site name="{side}_foot_sole" pos="{nums(foot_x, 0, -wearer.ankle_height - plate)}"/>')
    _write_joint_hardware(xml, mounts, side, "ankle")
    _write_cylinder_end(xml, mounts, side, "ankle", "child")
    xml.close()


def _write_arm(xml, wearer, mounts, side, payload_kg):
    """One arm: the shoulder cylinder's back-frame end, then upper arm, forearm and hand (m, kg)."""
    shoulder_y = _side_sign(side) * wearer.shoulder_y
    xml.add(f'<!-- {side} arm -->')
    # shoulder barrel on the back frame (pelvis body), relative to the shoulder joint at (0, shoulder_y, trunk)
    _write_cylinder_end(xml, mounts, side, "shoulder", "parent", (0.0, wearer.trunk), joint_y=shoulder_y)
    _open_limb_link(xml, wearer, side, "upper_arm", (0, shoulder_y, wearer.trunk))
    _write_joint_hardware(xml, mounts, side, "shoulder")
    _write_cylinder_end(xml, mounts, side, "shoulder", "child")
    _write_cylinder_end(xml, mounts, side, "elbow", "parent", (0.0, -wearer.upper_arm))
    _open_limb_link(xml, wearer, side, "forearm", (0, 0, -wearer.upper_arm))
    _write_joint_hardware(xml, mounts, side, "elbow")
    _write_cylinder_end(xml, mounts, side, "elbow", "child")
    _write_hand(xml, wearer, side, payload_kg)
    xml.close()  # forearm
    xml.close()  # upper arm


def _write_hand(xml, wearer, side, payload_kg):
    """The hand, rigid on the forearm: Winter's hand box, the Table-1 gauntlet and half the payload (m, kg)."""
    sgn = _side_sign(side)
    xml.open(f'<body name="{side}_hand" pos="{nums(0, 0, -wearer.forearm)}">')
    xml.add('<!-- no wrist DOF: the hand is rigid on the forearm (the 3 kg wrist actuator is left out) -->')
    hand_com_z = -wearer.com_frac["hand"] * wearer.hand
    xml.open(f'<body name="{side}_hand_wearer">')
    xml.add(f'<geom name="{side}_hand" class="skin" type="box" size="{nums(0.025, 0.04, 0.5 * wearer.hand)}" '
            f'pos="{nums(0, 0, hand_com_z)}" mass="{num(wearer.mass["hand"])}"/>')
    xml.close()
    xml.open(f'<body name="{side}_hand_exo">')
    xml.add(f'<!-- Table 1: hand {EXO_LINK_MASS["hand"]} kg, gauntlet -->')
    xml.add(f'<geom name="{side}_gauntlet" class="exo_link" size="0.035 0.012 {num(0.35 * wearer.hand)}" '
            f'pos="{nums(0, sgn * 0.052, hand_com_z)}" mass="{num(EXO_LINK_MASS["hand"])}"/>')
    xml.close()
    xml.add(f'<geom name="{side}_hand_collision" class="collision" type="box" '
            f'size="{nums(0.03, 0.05, 0.5 * wearer.hand)}" pos="{nums(0, 0, hand_com_z)}"/>')
    xml.open(f'<body name="{side}_hand_payload" pos="{nums(0, 0, -wearer.hand)}">')
    xml.add('<!-- half the payload (carried in both hands); body.load_model(payload_kg=...) overrides -->')
    xml.add(f'<geom name="{side}_payload" type="box" size="0.06 0.06 0.06" pos="0 0 -0.04" '
            f'mass="{num(0.5 * payload_kg)}" material="payload"/>')
    xml.close()
    xml.close()


def _write_cylinders(xml):
    """One spatial tendon, motor and three sensors per cylinder, in exo_mj.constants.CYLINDERS order (m, N)."""
    xml.open('<tendon>')
    for cyl in C.CYLINDERS:
        joint_type = C.CYLINDER_TYPE[cyl]
        g = C.CYLINDER_GEOMETRY[joint_type]
        lmin = g["stroke"] + g["dead_length"]
        xml.add(f'<!-- {joint_type}: bore {g["bore"] * 1e3:g} mm, stroke {g["stroke"]:g} m; range = '
                '[stroke + dead length, + stroke] -->')
        xml.open(f'<spatial name="{cyl}" class="cyl" range="{nums(lmin, lmin + g["stroke"])}">')
        xml.add(f'<site site="{cyl}_base"/>')
        xml.add(f'<site site="{cyl}_rod"/>')
        xml.close("spatial")
    xml.close("tendon")
    xml.blank()
    xml.open('<actuator>')
    xml.add('<!-- drive order = exo_mj.constants.CYLINDERS; ctrlrange = +-pi/4 bore^2 x 210 bar (cap side) -->')
    for cyl in C.CYLINDERS:
        force = C.max_extend_force(C.CYLINDER_TYPE[cyl])
        xml.add(f'<motor name="{cyl}" class="hydraulic" tendon="{cyl}" ctrlrange="{nums(-force, force)}"/>')
    xml.close("actuator")
    xml.blank()
    xml.open('<sensor>')
    for cyl in C.CYLINDERS:
        xml.add(f'<tendonpos name="{cyl}_length" tendon="{cyl}"/>')
        xml.add(f'<tendonvel name="{cyl}_vel" tendon="{cyl}"/>')
        xml.add(f'<actuatorfrc name="{cyl}_force" actuator="{cyl}"/>')
    xml.close("sensor")


def _write_keyframes(xml, keyframe_root):
    """One <key> per exo_mj.constants.KEYFRAMES entry (qpos in m and rad)."""
    xml.open('<keyframe>')
    for key in C.KEYFRAMES:
        xml.add(f'<key name="{key}" qpos="{nums(*keyframe_qpos_list(key, keyframe_root))}"/>')
    xml.close("keyframe")


def keyframe_qpos_list(key, keyframe_root=None):
    """qpos (planar root) of a keyframe: root_x, root_z, root_pitch, then the 10 joints in tree order."""
    kd = KEYFRAME_DEG[key]
    rx, rz, pitch = (keyframe_root or {}).get(key, (0.0, 0.0, kd["root_pitch"] * DEG))
    q = [rx, rz, pitch]
    tree_order = [f"{s}_{j}" for s in C.SIDES for j in ("hip", "knee", "ankle")]
    tree_order += [f"{s}_{j}" for s in C.SIDES for j in ("shoulder", "elbow")]
    for name in tree_order:
        jt = name.split("_", 1)[1]
        q.append(kd.get(name, kd.get(jt, 0.0)) * DEG)
    return q


def solve_keyframes(xml):
    """Root (x, z, pitch) per keyframe: the lowest sole corner touches z = 0, the ankles are centred on x = 0.

    root_z is the pelvis slide relative to its rest height in the XML. For ``walk_start`` (double support at the
    left heel strike) the trunk pitch is solved too, so that the left heel and the right toe both touch the floor;
    the other keyframes keep the pitch of KEYFRAME_DEG.
    """
    import mujoco

    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)

    def lowest(qpos):
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        return np.array([_box_min_z(model, data, f"{s}_foot_collision") for s in C.SIDES])

    out = {}
    for key in C.KEYFRAMES:
        q = np.array(model.key(key).qpos)
        q[:2] = 0.0
        if key == "walk_start":
            def height_difference(pitch):
                q[2] = pitch
                z = lowest(q)
                return z[0] - z[1]

            q[2] = round(brentq(height_difference, -0.3, 0.3, xtol=1e-10), ROUND)
        zmin = lowest(q).min()
        ankle_x = np.mean([data.xpos[model.body(f"{s}_foot").id][0] for s in C.SIDES])
        out[key] = (round(-ankle_x, ROUND), round(-zmin, ROUND), float(q[2]))
    return out


def _box_min_z(model, data, geom):
    """Lowest world z of the 8 corners of a box geom (m)."""
    g = model.geom(geom).id
    size = model.geom_size[g]
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * size
    world = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
    return world[:, 2].min()


def generate():
    """The final exo.xml text (two passes: geometry, then keyframe root heights)."""
    xml0 = build_xml()
    return build_xml(keyframe_root=solve_keyframes(xml0))


def report():
    """Print the solved mounts and the planar length ranges (the MuJoCo-side numbers are in body.check_model)."""
    for jt in MOUNTS:
        p, c, psi = solve_mount(jt)
        lo, hi = GAIT_RANGE_DEG[jt]
        q = np.linspace(lo, hi, 200) * DEG
        Lq = planar_length(jt, q)
        lmin = C.retracted_length(jt)
        lmax = lmin + C.CYLINDER_GEOMETRY[jt]["stroke"]
        r = np.gradient(Lq, q)
        print(f"{jt:9s} parent {p[0]:+.4f} {p[1]:+.4f}  child {c[0]:+.4f} {c[1]:+.4f}  psi_s {psi:.3f}  "
              f"L {Lq.min():.4f}..{Lq.max():.4f} in [{lmin:.3f}, {lmax:.3f}] margin "
              f"{min(Lq.min() - lmin, lmax - Lq.max()) * 1e3:.1f} mm  r {r.min():+.4f}..{r.max():+.4f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if models/exo.xml is not the generated text")
    ap.add_argument("--report", action="store_true", help="print the mount geometry")
    args = ap.parse_args(argv)
    if args.report:
        report()
        return 0
    xml = generate()
    if args.check:
        same = EXO_XML.exists() and EXO_XML.read_text() == xml
        print("models/exo.xml is up to date" if same else "models/exo.xml differs from build_exo.py output")
        return 0 if same else 1
    EXO_XML.write_text(xml)
    print(f"wrote {EXO_XML}")
    return 0


if __name__ == "__main__":
    sys.exit(main())