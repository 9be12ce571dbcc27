"""The wearer's segment lengths, masses and centres of mass, for ``models/build_exo.py``.

Source: D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (2009), Table 4.1 (segment mass
fractions, COM fractions from the proximal end) and Fig. 4.1 (segment lengths as fractions of the height H). The
assumptions Winter does not give are listed below and in models/README.md. Units: m, kg.
"""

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


class Anthropometry:
    """Segment lengths (m), masses (kg) and COM offsets (m) for a wearer of mass ``mass`` (kg), height ``height`` (m).

    ``mass`` and ``com_frac`` are keyed by Winter's segment names; the lengths are attributes named after the links
    (``thigh``, ``shank``, ``trunk``, ``upper_arm``, ``forearm``, ``hand``).
    """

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
        # foot COM (= centre of the foot box) in front of the ankle axis: heel at -ANKLE_FROM_HEEL, COM at half length
        self.foot_com_x = -ANKLE_FROM_HEEL * self.foot_length + 0.5 * self.foot_length
        self.hip_y = 0.5 * HIP_JOINT_SPACING * FIG41["hip_width"] * H
        self.shoulder_y = 0.5 * FIG41["shoulder_width"] * H
        self.head_com = (HEAD_COM_HEIGHT - FIG41["hip_height"]) * H  # above the hip joints
        self.hip_height = FIG41["hip_height"] * H
