"""Generate ``models/exo.xml`` from the anthropometric tables and the paper's masses.

Usage::

    .venv/bin/python models/build_exo.py            # rewrite models/exo.xml
    .venv/bin/python models/build_exo.py --check    # exit 1 if models/exo.xml differs from the generated text
    .venv/bin/python models/build_exo.py --report   # print mount geometry, lengths and moment arms

Every number that goes into the XML is defined here, next to its source (see also models/README.md):

* Wearer: D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (2009), Table 4.1 (segment mass
  fractions, COM fractions from the proximal end) and Fig. 4.1 (segment lengths as fractions of the height H).
* Exoskeleton links: Table 1 of Borovin, Kostyuk, Seet (2004) ("paper"); hydraulics: its Table 2.
* Cylinder sizes: ``exo_mj.constants.CYLINDER_GEOMETRY``; lever arms: Table 3 (torque / force).

The mount points are solved here (``solve_mount``) so that the moment arm at the ``squat`` keyframe equals Table 3,
and the keyframes' root heights are solved with MuJoCo so that the feet rest on the floor.
"""

import argparse
import math
import pathlib
import sys

import numpy as np
from scipy.optimize import brentq

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
from exo_mj import constants as C  # noqa: E402

EXO_XML = HERE / "exo.xml"
DEG = math.pi / 180.0

# ---------------------------------------------------------------------------------------------------------------
# Wearer (Winter 2009, Table 4.1 and Fig. 4.1)
# ---------------------------------------------------------------------------------------------------------------
WEARER_MASS = 75.0  # kg, default wearer
WEARER_HEIGHT = 1.75  # m
# segment: (mass fraction of body mass, COM distance from proximal end as fraction of segment length)
WINTER_MASS_COM = {
    "hand": (0.006, 0.506),  # wrist axis -> knuckle II middle finger
    "forearm": (0.016, 0.430),  # elbow axis -> ulnar styloid
    "upper_arm": (0.028, 0.436),  # glenohumeral axis -> elbow axis
    "foot": (0.0145, 0.50),  # lateral malleolus -> head metatarsal II
    "shank": (0.0465, 0.433),  # "leg": femoral condyles -> medial malleolus
    "thigh": (0.100, 0.433),  # greater trochanter -> femoral condyles
    "head_neck": (0.081, 1.000),  # C7-T1 and 1st rib -> ear canal
    "trunk": (0.497, 0.50),  # greater trochanter -> glenohumeral joint
}
# Fig. 4.1 heights and lengths as fractions of H
FIG41 = {
    "shoulder_height": 0.818,
    "hip_height": 0.530,
    "knee_height": 0.285,
    "ankle_height": 0.039,
    "chin_height": 0.870,
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,
    "foot_length": 0.152,
    "foot_width": 0.055,
    "shoulder_width": 0.259,
    "hip_width": 0.191,
}
# Assumptions not in Winter (documented in models/README.md):
ANKLE_FROM_HEEL = 0.25  # ankle axis 1/4 of the foot length in front of the heel; MT-II head at 3/4 -> COM at 1/2
HIP_JOINT_SPACING = 0.5  # hip joint centres are 0.5 x Winter's hip width (greater trochanters) apart
HEAD_COM_HEIGHT = 0.935  # fraction of H: ear canal ~ midway between chin (0.870) and vertex (1.0)

# ---------------------------------------------------------------------------------------------------------------
# Exoskeleton links (paper Table 1; rotary actuators NOT used, wrist actuator left out) and hydraulics (Table 2)
# ---------------------------------------------------------------------------------------------------------------
EXO_LINK_MASS = {
    "upper_arm": 4.29,
    "forearm": 2.16,
    "hand": 3.00,
    "thigh": 4.67,
    "shank": 4.39,  # "calf"
    "foot": 2.50,
}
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
# Joints: sagittal hinges. ``axis`` gives the sign convention of hydraulics-data.md §6 (flexion / dorsiflexion +).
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
    # hydraulics-data.md §6.2 at 0 % (left, heel strike) and 50 % (right); arms swing opposite to the legs.
    "walk_start": dict(root_pitch=0.0, left_hip=25.0, left_knee=3.0, left_ankle=0.0, right_hip=-10.0,
                       right_knee=10.0, right_ankle=8.0, left_shoulder=-15.0, left_elbow=20.0,
                       right_shoulder=15.0, right_elbow=25.0),
}

# Joint angle ranges (deg) over which each cylinder must stay inside its stroke: stand-up path squat -> standing
# plus arm raise (shoulder 0 -> 90, elbow 0 -> 30) and the walking table (hydraulics-data.md §6.2, arms ±25 / 10-40).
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

ROUND = 5  # decimals of lengths written to the XML (10 um)


def _f(x):
    """Format a float for the XML (trailing zeros stripped)."""
    s = f"{x:.{ROUND}f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


def _v(*xs):
    return " ".join(_f(x) for x in xs)


# ---------------------------------------------------------------------------------------------------------------
# Geometry
# ---------------------------------------------------------------------------------------------------------------
class Anthropometry:
    """Segment lengths (m), masses (kg) and COM offsets (m) for a wearer of mass ``mass`` and height ``height``."""

    def __init__(self, mass=WEARER_MASS, height=WEARER_HEIGHT):
        H = height
        self.H = H
        self.mass = {k: v[0] * mass for k, v in WINTER_MASS_COM.items()}
        self.com_frac = {k: v[1] for k, v in WINTER_MASS_COM.items()}
        self.thigh = (FIG41["hip_height"] - FIG41["knee_height"]) * H
        self.shank = (FIG41["knee_height"] - FIG41["ankle_height"]) * H
        self.ankle_height = FIG41["ankle_height"] * H
        self.trunk = (FIG41["shoulder_height"] - FIG41["hip_height"]) * H  # hip -> shoulder joint
        self.upper_arm = FIG41["upper_arm"] * H
        self.forearm = FIG41["forearm"] * H
        self.hand = FIG41["hand"] * H
        self.foot_length = FIG41["foot_length"] * H
        self.foot_width = FIG41["foot_width"] * H
        self.hip_y = 0.5 * HIP_JOINT_SPACING * FIG41["hip_width"] * H
        self.shoulder_y = 0.5 * FIG41["shoulder_width"] * H
        self.head_com = (HEAD_COM_HEIGHT - FIG41["hip_height"]) * H  # above the hip joints
        self.hip_height = FIG41["hip_height"] * H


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
def _cap(name, p0, p1, radius, cls, extra=""):
    return (f'<geom name="{name}" class="{cls}" type="capsule" size="{_f(radius)}" '
            f'fromto="{_v(*p0, *p1)}"{extra}/>')


def _segment_capsule(name, length, com_frac, radius, mass, y=0.0, cls="wearer"):
    """A capsule hanging down -z from the proximal joint, centred on the segment COM (so its COM is Winter's)."""
    zc = -com_frac * length
    half = min(com_frac, 1.0 - com_frac) * length - radius
    half = max(half, 0.25 * length)
    return _cap(name, (0, y, zc + half), (0, y, zc - half), radius, cls, f' mass="{_f(mass)}"')


def build_xml(payload_kg=DEFAULT_PAYLOAD, keyframe_root=None):
    """The MJCF text of models/exo.xml.

    ``keyframe_root``: {key: (root_x, root_z, root_pitch)} from :func:`solve_keyframes` (None: placeholders).
    """
    A = Anthropometry()
    mounts = {j: solve_mount(j) for j in MOUNTS}
    L = []
    w = L.append

    w('<!--')
    w('  exo_mj exoskeleton + wearer (sagittal plane), GENERATED by models/build_exo.py: edit that file, not this one.')
    w('  Sources: wearer = Winter, Biomechanics and Motor Control of Human Movement, 4th ed., Table 4.1 / Fig. 4.1')
    w(f'  (mass {_f(WEARER_MASS)} kg, height {_f(WEARER_HEIGHT)} m); '
      'exo links = Borovin, Kostyuk, Seet (2004) Table 1;')
    w('  hydraulics = Table 2; cylinder sizes = exo_mj/constants.py; lever arms = Table 3. Units SI, angles rad.')
    w('  World: x forward, y left, z up. Joint signs: hip/shoulder/elbow flexion +, knee flexion +, ankle')
    w('  dorsiflexion +. Mass bookkeeping: bodies named *_exo, *_hyd, *_wearer, *_payload (see models/README.md).')
    w('-->')
    w('<mujoco model="exo">')
    w('  <compiler angle="radian" autolimits="true"/>')
    w('  <option timestep="0.0005" integrator="implicitfast"/>')
    w('  <visual>')
    w('    <global offwidth="1280" offheight="720"/>')
    w('  </visual>')
    w('')
    w('  <default>')
    w('    <default class="exo">')
    w('      <joint type="hinge" axis="0 1 0" damping="2" armature="0.02"/>')
    w('      <geom contype="0" conaffinity="0" group="1"/>')
    w('      <site group="5" size="0.01"/>')
    w('      <default class="visual">')
    w('        <geom group="2" mass="0" density="0" material="metal"/>')
    w('      </default>')
    w('      <default class="collision">')
    w('        <!-- only collision geoms touch the floor (floor contype=1): no self-collision -->')
    w('        <geom group="3" mass="0" density="0" conaffinity="1" condim="3" friction="1 0.005 0.0001"'
      ' rgba="0.9 0.2 0.2 0.4"/>')
    w('      </default>')
    w('      <default class="wearer">')
    w('        <geom group="1" material="fabric"/>')
    w('        <default class="skin">')
    w('          <geom material="skin"/>')
    w('        </default>')
    w('      </default>')
    w('      <default class="exo_link">')
    w('        <geom group="1" type="box" material="metal"/>')
    w('      </default>')
    w('      <default class="hyd_part">')
    w('        <geom group="1" material="hydraulic"/>')
    w('      </default>')
    w('      <default class="cyl_mount">')
    w('        <site group="4" type="sphere" size="0.012" rgba="0.95 0.75 0.1 1"/>')
    w('      </default>')
    w('      <default class="cyl">')
    w('        <!-- drawn as the cylinder: width = barrel radius -->')
    w('        <tendon limited="true" width="0.018" rgba="0.8 0.18 0.1 1"/>')
    w('      </default>')
    w('      <default class="hydraulic">')
    w('        <!-- ctrl = cylinder force in N, positive extends; gear 1 on the tendon -->')
    w('        <motor gear="1" ctrllimited="true"/>')
    w('      </default>')
    w('    </default>')
    w('  </default>')
    w('')
    w('  <asset>')
    w('    <material name="skin" rgba="0.87 0.67 0.53 1"/>')
    w('    <material name="fabric" rgba="0.33 0.38 0.3 1"/>')
    w('    <material name="metal" rgba="0.72 0.74 0.78 1" specular="0.9" shininess="0.8" reflectance="0.1"/>')
    w('    <material name="hydraulic" rgba="0.8 0.18 0.1 1" specular="0.6" shininess="0.6"/>')
    w('    <material name="valve" rgba="0.12 0.12 0.12 1" specular="0.5"/>')
    w('    <material name="power_pack" rgba="0.85 0.45 0.1 1" specular="0.4"/>')
    w('    <material name="payload" rgba="0.55 0.38 0.2 1"/>')
    w('  </asset>')
    w('')

    # ----- worldbody
    ind = "  "

    def line(depth, text):
        w(ind * depth + text)

    line(1, '<worldbody>')
    line(2, f'<body name="pelvis" childclass="exo" pos="0 0 {_f(A.hip_height)}">')
    line(3, '<!-- planar root; body.load_model(free_root=True) swaps these for a free joint -->')
    line(3, '<joint name="root_x" type="slide" axis="1 0 0" damping="0" armature="0"/>')
    line(3, '<joint name="root_z" type="slide" axis="0 0 1" damping="0" armature="0"/>')
    line(3, '<joint name="root_pitch" type="hinge" axis="0 1 0" damping="0" armature="0"/>')
    line(3, '<site name="pelvis_origin" pos="0 0 0"/>')
    line(3, _cap("pelvis_bar", (0, -A.hip_y - 0.09, 0), (0, A.hip_y + 0.09, 0), 0.025, "visual"))
    # trunk (Winter "trunk": greater trochanter -> glenohumeral, COM at 0.50) as an ellipsoid centred on its COM
    tz = A.com_frac["trunk"] * A.trunk
    line(3, '<body name="trunk_wearer">')
    line(4, f'<!-- Winter trunk {WINTER_MASS_COM["trunk"][0]} x {_f(WEARER_MASS)} kg, COM 0.50 of hip->shoulder -->')
    trunk_size = _v(0.11, A.shoulder_y - 0.06, 0.5 * A.trunk + 0.03)
    line(4, f'<geom name="trunk" class="wearer" type="ellipsoid" size="{trunk_size}" '
            f'pos="0 0 {_f(tz)}" mass="{_f(A.mass["trunk"])}"/>')
    line(3, '</body>')
    line(3, _cap("trunk_collision", (0, 0, 0.05), (0, 0, A.trunk - 0.05), 0.12, "collision"))
    line(3, f'<geom name="head_collision" class="collision" type="sphere" size="0.105" pos="0.01 0 {_f(A.head_com)}"/>')
    line(3, '<body name="head_wearer">')
    line(4, '<!-- Winter head and neck, COM at the ear canal (~0.935 H) -->')
    line(4, f'<geom name="head" class="skin" type="sphere" size="0.105" pos="0.01 0 {_f(A.head_com)}" '
            f'mass="{_f(A.mass["head_neck"])}"/>')
    line(4, _cap("neck", (0, 0, A.trunk - 0.02), (0, 0, A.head_com - 0.08), 0.045, "visual", ' material="skin"'))
    line(3, '</body>')
    line(3, '<body name="back_frame_exo">')
    line(4, '<!-- Table 1: supporting bracket at back 5.61 kg, components at back 20 kg -->')
    line(4, f'<geom name="back_bracket" class="exo_link" size="0.015 {_f(A.shoulder_y - 0.03)} {_f(0.5 * A.trunk)}" '
            f'pos="-0.14 0 {_f(0.5 * A.trunk)}" mass="{_f(BACK_BRACKET_MASS)}"/>')
    line(4, f'<geom name="back_components" class="exo_link" size="0.05 0.15 0.12" pos="-0.2 0 {_f(0.62 * A.trunk)}" '
            f'mass="{_f(BACK_COMPONENTS_MASS)}" material="valve"/>')
    line(4, _cap("hip_frame", (-0.14, -A.hip_y - 0.13, 0.0), (-0.14, A.hip_y + 0.13, 0.0), 0.02, "visual"))
    line(3, '</body>')
    line(3, '<body name="power_pack_hyd">')
    line(4, '<!-- Table 2: pump 8 kg inside the tank 10 kg, low on the back frame -->')
    line(4, f'<geom name="tank" class="hyd_part" type="box" size="0.07 0.13 0.10" pos="-0.23 0 {_f(0.22 * A.trunk)}" '
            f'mass="{_f(TANK_MASS)}" material="power_pack"/>')
    line(4, f'<geom name="pump" class="hyd_part" type="cylinder" size="0.05 0.06" pos="-0.23 0 {_f(0.22 * A.trunk)}" '
            f'mass="{_f(PUMP_MASS)}" material="valve"/>')
    line(3, '</body>')

    def cylinder_parts(depth, side, jt, end, link_joint_pos=(0.0, 0.0)):
        """Sites and lumped hydraulic masses at one end of a cylinder, in the current link's frame."""
        sgn = 1 if side == "left" else -1
        parent_xz, child_xz, _ = mounts[jt]
        link = "parent" if end == "parent" else "child"
        xz = parent_xz if link == "parent" else child_xz
        x = link_joint_pos[0] + xz[0]
        z = link_joint_pos[1] + xz[1]
        base_here = MOUNTS[jt]["base_on"] == link
        role = "base" if base_here else "rod"
        y = sgn * CYL_PLANE_OFFSET[jt] + link_joint_pos_y[0]
        name = f"{side}_{jt}_cyl"
        line(depth, f'<site name="{name}_{role}" class="cyl_mount" pos="{_v(x, y, z)}"/>')
        half = 0.5 * CYLINDER_MASS[jt]
        if base_here:
            line(depth, f'<body name="{name}_barrel_hyd" pos="{_v(x, y, z)}">')
            line(depth + 1, f'<!-- Table 2: half the {jt} cylinder ({_f(half)} kg) + servo valve and manifold, lumped '
                 'at the barrel mount -->')
            line(depth + 1, f'<geom name="{name}_barrel_end" class="hyd_part" type="sphere" size="0.025" '
                 f'mass="{_f(half)}"/>')
            line(depth + 1, f'<geom name="{side}_{jt}_valve" class="hyd_part" type="box" size="0.04 0.023 0.04" '
                 f'pos="0 {_f(sgn * 0.05)} 0" mass="{_f(VALVE_MANIFOLD_MASS)}" material="valve"/>')
            line(depth, '</body>')
        else:
            line(depth, f'<body name="{name}_rod_hyd" pos="{_v(x, y, z)}">')
            line(depth + 1, f'<!-- Table 2: half the {jt} cylinder ({_f(half)} kg), lumped at the rod eye -->')
            line(depth + 1, f'<geom name="{name}_rod_end" class="hyd_part" type="sphere" size="0.018" '
                 f'mass="{_f(half)}" material="metal"/>')
            line(depth, '</body>')
        return x, y, z

    # lateral (y) position of the current joint in the frame of the link being written; set before each
    # cylinder_parts call (the pelvis holds the hip and shoulder joints off its centre line)
    link_joint_pos_y = [0.0]

    for side in C.SIDES:
        sgn = 1 if side == "left" else -1
        hy = sgn * A.hip_y
        # hip cylinder end on the pelvis
        link_joint_pos_y[0] = hy
        line(3, f'<!-- {side} leg -->')
        cylinder_parts(3, side, "hip", "parent")
        hip_lever_tip = (mounts["hip"][0][0], hy + sgn * CYL_PLANE_OFFSET["hip"], mounts["hip"][0][1])
        line(3, _cap(f"{side}_hip_lever", (0, hy + sgn * 0.08, 0), hip_lever_tip, 0.012, "visual"))
        lo, hi = JOINT_RANGE_DEG["hip"]
        line(3, f'<body name="{side}_thigh" pos="{_v(0, hy, 0)}">')
        line(4, f'<joint name="{side}_hip" axis="0 {JOINT_AXIS["hip"]} 0" range="{_v(lo * DEG, hi * DEG)}"/>')
        line(4, '<body name="' + side + '_thigh_wearer">')
        line(5, _segment_capsule(f"{side}_thigh", A.thigh, A.com_frac["thigh"], 0.07, A.mass["thigh"]))
        line(4, '</body>')
        line(4, f'<body name="{side}_thigh_exo">')
        line(5, f'<!-- Table 1: link hip-knee {EXO_LINK_MASS["thigh"]} kg, lateral bar -->')
        line(5, f'<geom name="{side}_thigh_bar" class="exo_link" size="0.02 0.01 {_f(0.5 * A.thigh)}" '
                f'pos="{_v(0, sgn * 0.09, -0.5 * A.thigh)}" mass="{_f(EXO_LINK_MASS["thigh"])}"/>')
        line(4, '</body>')
        line(4, _cap(f"{side}_thigh_collision", (0, 0, -0.1), (0, 0, -A.thigh), 0.06, "collision"))
        line(4, _cap(f"{side}_hip_disc", (0, sgn * 0.07, 0), (0, sgn * 0.14, 0), 0.035, "visual"))
        link_joint_pos_y[0] = 0.0
        cylinder_parts(4, side, "hip", "child")
        cylinder_parts(4, side, "knee", "parent", (0.0, -A.thigh))
        lo, hi = JOINT_RANGE_DEG["knee"]
        line(4, f'<body name="{side}_shank" pos="{_v(0, 0, -A.thigh)}">')
        line(5, f'<joint name="{side}_knee" axis="0 {JOINT_AXIS["knee"]} 0" range="{_v(lo * DEG, hi * DEG)}"/>')
        line(5, f'<body name="{side}_shank_wearer">')
        line(6, _segment_capsule(f"{side}_shank", A.shank, A.com_frac["shank"], 0.05, A.mass["shank"]))
        line(5, '</body>')
        line(5, f'<body name="{side}_shank_exo">')
        line(6, f'<!-- Table 1: link knee-ankle ("calf") {EXO_LINK_MASS["shank"]} kg -->')
        line(6, f'<geom name="{side}_shank_bar" class="exo_link" size="0.02 0.01 {_f(0.5 * A.shank)}" '
                f'pos="{_v(0, sgn * 0.09, -0.5 * A.shank)}" mass="{_f(EXO_LINK_MASS["shank"])}"/>')
        line(5, '</body>')
        line(5, _cap(f"{side}_shank_collision", (0, 0, 0), (0, 0, -A.shank + 0.08), 0.05, "collision"))
        line(5, _cap(f"{side}_knee_disc", (0, sgn * 0.06, 0), (0, sgn * 0.14, 0), 0.035, "visual"))
        line(5, _cap(f"{side}_knee_lever", (0, sgn * 0.13, 0), (mounts["knee"][1][0], sgn * 0.13,
                                                               mounts["knee"][1][1]), 0.012, "visual"))
        cylinder_parts(5, side, "knee", "child")
        cylinder_parts(5, side, "ankle", "parent", (0.0, -A.shank))
        lo, hi = JOINT_RANGE_DEG["ankle"]
        line(5, f'<body name="{side}_foot" pos="{_v(0, 0, -A.shank)}">')
        line(6, f'<joint name="{side}_ankle" axis="0 {JOINT_AXIS["ankle"]} 0" range="{_v(lo * DEG, hi * DEG)}"/>')
        heel_x = -ANKLE_FROM_HEEL * A.foot_length
        fx = heel_x + 0.5 * A.foot_length  # foot box centre = Winter COM (see ANKLE_FROM_HEEL)
        line(6, f'<body name="{side}_foot_wearer">')
        foot_size = _v(0.5 * A.foot_length, 0.5 * A.foot_width, 0.5 * A.ankle_height)
        line(7, f'<geom name="{side}_foot" class="wearer" type="box" size="{foot_size}" '
                f'pos="{_v(fx, 0, -0.5 * A.ankle_height)}" mass="{_f(A.mass["foot"])}" material="fabric"/>')
        line(6, '</body>')
        plate = 0.012  # m, sole plate thickness
        sole_z = -A.ankle_height - plate
        line(6, f'<body name="{side}_foot_exo">')
        line(7, f'<!-- Table 1: foot {EXO_LINK_MASS["foot"]} kg, as the sole plate (12 mm) -->')
        plate_size = _v(0.5 * A.foot_length + 0.01, 0.5 * A.foot_width + 0.01, 0.5 * plate)
        line(7, f'<geom name="{side}_sole_plate" class="exo_link" size="{plate_size}" '
                f'pos="{_v(fx, 0, -A.ankle_height - 0.5 * plate)}" mass="{_f(EXO_LINK_MASS["foot"])}"/>')
        line(6, '</body>')
        line(6, f'<geom name="{side}_foot_collision" class="collision" type="box" size="{plate_size}" '
                f'pos="{_v(fx, 0, -A.ankle_height - 0.5 * plate)}"/>')
        line(6, f'<site name="{side}_foot_sole" pos="{_v(fx, 0, sole_z)}"/>')
        line(6, _cap(f"{side}_ankle_disc", (0, sgn * 0.055, 0), (0, sgn * 0.12, 0), 0.03, "visual"))
        line(6, _cap(f"{side}_heel_spur", (0, sgn * 0.11, 0), (mounts["ankle"][1][0], sgn * 0.11,
                                                              mounts["ankle"][1][1]), 0.012, "visual"))
        cylinder_parts(6, side, "ankle", "child")
        line(5, '</body>')
        line(4, '</body>')
        line(3, '</body>')

    for side in C.SIDES:
        sgn = 1 if side == "left" else -1
        sy = sgn * A.shoulder_y
        link_joint_pos_y[0] = sy
        line(3, f'<!-- {side} arm -->')
        # shoulder barrel on the back frame (pelvis body), relative to the shoulder joint at (0, sy, trunk)
        cylinder_parts(3, side, "shoulder", "parent", (0.0, A.trunk))
        lo, hi = JOINT_RANGE_DEG["shoulder"]
        line(3, f'<body name="{side}_upper_arm" pos="{_v(0, sy, A.trunk)}">')
        line(4, f'<joint name="{side}_shoulder" axis="0 {JOINT_AXIS["shoulder"]} 0" '
                f'range="{_v(lo * DEG, hi * DEG)}"/>')
        line(4, f'<body name="{side}_upper_arm_wearer">')
        line(5, _segment_capsule(f"{side}_upper_arm", A.upper_arm, A.com_frac["upper_arm"], 0.045,
                                 A.mass["upper_arm"]))
        line(4, '</body>')
        line(4, f'<body name="{side}_upper_arm_exo">')
        line(5, f'<!-- Table 1: link shoulder-elbow {EXO_LINK_MASS["upper_arm"]} kg -->')
        line(5, f'<geom name="{side}_upper_arm_bar" class="exo_link" size="0.018 0.01 {_f(0.5 * A.upper_arm)}" '
                f'pos="{_v(0, sgn * 0.065, -0.5 * A.upper_arm)}" mass="{_f(EXO_LINK_MASS["upper_arm"])}"/>')
        line(4, '</body>')
        line(4, _cap(f"{side}_shoulder_disc", (0, sgn * 0.04, 0), (0, sgn * 0.11, 0), 0.035, "visual"))
        line(4, _cap(f"{side}_shoulder_lever", (0, sgn * 0.10, 0), (mounts["shoulder"][1][0], sgn * 0.10,
                                                                   mounts["shoulder"][1][1]), 0.01, "visual"))
        link_joint_pos_y[0] = 0.0
        cylinder_parts(4, side, "shoulder", "child")
        cylinder_parts(4, side, "elbow", "parent", (0.0, -A.upper_arm))
        lo, hi = JOINT_RANGE_DEG["elbow"]
        line(4, f'<body name="{side}_forearm" pos="{_v(0, 0, -A.upper_arm)}">')
        line(5, f'<joint name="{side}_elbow" axis="0 {JOINT_AXIS["elbow"]} 0" range="{_v(lo * DEG, hi * DEG)}"/>')
        line(5, f'<body name="{side}_forearm_wearer">')
        line(6, _segment_capsule(f"{side}_forearm", A.forearm, A.com_frac["forearm"], 0.035, A.mass["forearm"],
                                 cls="skin"))
        line(5, '</body>')
        line(5, f'<body name="{side}_forearm_exo">')
        line(6, f'<!-- Table 1: link elbow-wrist {EXO_LINK_MASS["forearm"]} kg -->')
        line(6, f'<geom name="{side}_forearm_bar" class="exo_link" size="0.015 0.008 {_f(0.5 * A.forearm)}" '
                f'pos="{_v(0, sgn * 0.055, -0.5 * A.forearm)}" mass="{_f(EXO_LINK_MASS["forearm"])}"/>')
        line(5, '</body>')
        line(5, _cap(f"{side}_elbow_disc", (0, sgn * 0.03, 0), (0, sgn * 0.10, 0), 0.03, "visual"))
        line(5, _cap(f"{side}_olecranon_lever", (0, sgn * 0.09, 0), (mounts["elbow"][1][0], sgn * 0.09,
                                                                    mounts["elbow"][1][1]), 0.01, "visual"))
        cylinder_parts(5, side, "elbow", "child")
        line(5, f'<body name="{side}_hand" pos="{_v(0, 0, -A.forearm)}">')
        line(6, '<!-- no wrist DOF: the hand is rigid on the forearm (the 3 kg wrist actuator is left out) -->')
        line(6, f'<body name="{side}_hand_wearer">')
        hz = -A.com_frac["hand"] * A.hand
        line(7, f'<geom name="{side}_hand" class="skin" type="box" size="{_v(0.025, 0.04, 0.5 * A.hand)}" '
                f'pos="{_v(0, 0, hz)}" mass="{_f(A.mass["hand"])}"/>')
        line(6, '</body>')
        line(6, f'<body name="{side}_hand_exo">')
        line(7, f'<!-- Table 1: hand {EXO_LINK_MASS["hand"]} kg, gauntlet -->')
        line(7, f'<geom name="{side}_gauntlet" class="exo_link" size="0.035 0.012 {_f(0.35 * A.hand)}" '
                f'pos="{_v(0, sgn * 0.052, hz)}" mass="{_f(EXO_LINK_MASS["hand"])}"/>')
        line(6, '</body>')
        line(6, f'<geom name="{side}_hand_collision" class="collision" type="box" '
                f'size="{_v(0.03, 0.05, 0.5 * A.hand)}" '
                f'pos="{_v(0, 0, hz)}"/>')
        line(6, f'<body name="{side}_hand_payload" pos="{_v(0, 0, -A.hand)}">')
        line(7, '<!-- half the payload (carried in both hands); body.load_model(payload_kg=...) overrides -->')
        line(7, f'<geom name="{side}_payload" type="box" size="0.06 0.06 0.06" pos="0 0 -0.04" '
                f'mass="{_f(0.5 * payload_kg)}" material="payload"/>')
        line(6, '</body>')
        line(5, '</body>')
        line(4, '</body>')
        line(3, '</body>')

    line(2, '</body>')
    line(1, '</worldbody>')
    w('')

    # ----- tendons, actuators, sensors
    w('  <tendon>')
    for cyl in C.CYLINDERS:
        jt = C.CYLINDER_TYPE[cyl]
        g = C.CYLINDER_GEOMETRY[jt]
        lmin = g["stroke"] + g["dead_length"]
        w(f'    <!-- {jt}: bore {g["bore"] * 1e3:g} mm, stroke {g["stroke"]:g} m; range = [stroke + dead length, '
          '+ stroke] -->')
        w(f'    <spatial name="{cyl}" class="cyl" range="{_v(lmin, lmin + g["stroke"])}">')
        w(f'      <site site="{cyl}_base"/>')
        w(f'      <site site="{cyl}_rod"/>')
        w('    </spatial>')
    w('  </tendon>')
    w('')
    w('  <actuator>')
    w('    <!-- drive order = exo_mj.constants.CYLINDERS; ctrlrange = +-pi/4 bore^2 x 210 bar (cap side) -->')
    for cyl in C.CYLINDERS:
        F = C.max_extend_force(C.CYLINDER_TYPE[cyl])
        w(f'    <motor name="{cyl}" class="hydraulic" tendon="{cyl}" ctrlrange="{_v(-F, F)}"/>')
    w('  </actuator>')
    w('')
    w('  <sensor>')
    for cyl in C.CYLINDERS:
        w(f'    <tendonpos name="{cyl}_length" tendon="{cyl}"/>')
        w(f'    <tendonvel name="{cyl}_vel" tendon="{cyl}"/>')
        w(f'    <actuatorfrc name="{cyl}_force" actuator="{cyl}"/>')
    w('  </sensor>')
    w('')
    w('  <keyframe>')
    for key in C.KEYFRAMES:
        qpos = keyframe_qpos_list(key, keyframe_root)
        w(f'    <key name="{key}" qpos="{_v(*qpos)}"/>')
    w('  </keyframe>')
    w('</mujoco>')
    return "\n".join(_wrap(x) for x in L) + "\n"


def _wrap(text, width=120):
    """Break an over-long element line between attributes (continuation indented 4 more), to keep <= 120 columns."""
    stripped = text.lstrip()
    if len(text) <= width or not stripped.startswith("<") or stripped.startswith("<!--"):
        return text
    indent = " " * (len(text) - len(stripped) + 4)
    parts = stripped.replace('" ', '"\0').split("\0")
    out, cur = [], text[: len(text) - len(stripped)] + parts[0]
    for part in parts[1:]:
        if len(cur) + 1 + len(part) > width:
            out.append(cur)
            cur = indent + part
        else:
            cur += " " + part
    out.append(cur)
    return "\n".join(out)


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
