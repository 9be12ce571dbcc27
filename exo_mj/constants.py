"""Names and fixed numbers shared by the body model and the hydraulics (no mujoco import here).

The order of :data:`CYLINDERS` is the hydraulic drive index order: drive ``i`` is MuJoCo actuator ``i`` in
``models/exo.xml`` and tendon ``i`` (a test checks this). Units are SI (m, kg, N, Pa, rad).
"""

import math

SIDES = ("left", "right")

#: The 10 cylinders in hydraulic drive order (= MJCF actuator order = tendon order).
CYLINDERS = (
    "left_hip_cyl",
    "left_knee_cyl",
    "left_ankle_cyl",
    "right_hip_cyl",
    "right_knee_cyl",
    "right_ankle_cyl",
    "left_shoulder_cyl",
    "left_elbow_cyl",
    "right_shoulder_cyl",
    "right_elbow_cyl",
)

#: Cylinder -> the hinge joint it drives (sagittal plane; signs in models/README.md).
CYLINDER_JOINT = {name: name.removesuffix("_cyl") for name in CYLINDERS}

#: Cylinder -> joint type, the key of :data:`CYLINDER_GEOMETRY` and of the paper's Tables 1-3.
CYLINDER_TYPE = {name: name.removesuffix("_cyl").split("_", 1)[1] for name in CYLINDERS}

#: The 10 actuated hinge joints, in drive order.
JOINTS = tuple(CYLINDER_JOINT[c] for c in CYLINDERS)

#: Planar root joints of the default model (world x forward, z up, pitch about y).
ROOT_JOINTS = ("root_x", "root_z", "root_pitch")

#: Cylinder sizes in m: the one place of these numbers (exo_mj.hydraulics.params takes its defaults from here).
#: bore = piston diameter, rod = rod diameter, dead_length = pin-to-pin length minus stroke at full retraction.
CYLINDER_GEOMETRY = {
    "knee": dict(bore=0.025, rod=0.012, stroke=0.22, dead_length=0.10),
    "hip": dict(bore=0.032, rod=0.016, stroke=0.24, dead_length=0.10),
    "ankle": dict(bore=0.025, rod=0.012, stroke=0.14, dead_length=0.09),
    "shoulder": dict(bore=0.025, rod=0.012, stroke=0.16, dead_length=0.09),
    "elbow": dict(bore=0.020, rod=0.010, stroke=0.15, dead_length=0.09),
}

#: Maximum supply pressure of the A10VSO DR regulator used for the force limits (paper: 20-210 bar), Pa.
MAX_SUPPLY_PRESSURE = 210.0e5

#: Table 3 of the paper: joint torque / cylinder force = lever arm, m (stand-up mode).
TABLE3_LEVER_ARM = {"knee": 0.125, "hip": 0.100, "ankle": 0.125, "shoulder": 0.070, "elbow": 0.070}

#: Table 3 of the paper: constant cylinder loads in the stand-up mode, N.
TABLE3_FORCE = {"knee": 2960.0, "hip": 4038.0, "ankle": 2960.0, "shoulder": 4230.0, "elbow": 2342.0}

#: Table 1 of the paper: maximum joint torques of the rotary-actuator design, N m (legs: knee 90 deg, thigh
#: horizontal).
TABLE1_TORQUE = {"hip": 403.8, "knee": 370.1, "ankle": 370.1, "shoulder": 296.1, "elbow": 164.4}

#: Mass category suffixes of MJCF body names (see models/README.md, "Mass bookkeeping").
MASS_SUFFIX = {"exoskeleton": "_exo", "hydraulics": "_hyd", "wearer": "_wearer", "payload": "_payload"}

#: Keyframes defined in models/exo.xml.
KEYFRAMES = ("squat", "standing", "walk_start")


def cap_area(joint_type):
    """Cap-side piston area pi/4 * bore^2 of the cylinder of ``joint_type`` (m^2)."""
    return math.pi / 4.0 * CYLINDER_GEOMETRY[joint_type]["bore"] ** 2


def retracted_length(joint_type):
    """Pin-to-pin length at full retraction, stroke + dead_length (m)."""
    g = CYLINDER_GEOMETRY[joint_type]
    return g["stroke"] + g["dead_length"]


def max_extend_force(joint_type, pressure=MAX_SUPPLY_PRESSURE):
    """Cap-side force at ``pressure`` (Pa), N: the MJCF ctrlrange half-width."""
    return cap_area(joint_type) * pressure
