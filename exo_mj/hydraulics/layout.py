"""Index constants of the compiled hydraulic network: state, parameters, inputs and outputs.

Every array the kernels see is a flat float64 vector or a matrix with one row per drive; these constants name
their entries. Units are SI throughout; pressures are gauge (tank = 0 unless set otherwise).

* y (6 + 11 n,): the state, 6 pump states, then 11 per drive (drive i starts at NPUMP + NDRV i).
* G (NG,): global parameters; D (n, ND): per-drive parameters (packed by :mod:`exo_mj.hydraulics.network`).
* S (NS,): global inputs; U (n, NU): per-drive inputs (may change between body steps).
* O (n, NO): per-drive outputs; OG (NOG,): global outputs (forces, flows and the power terms of the ledger).
"""

# --- state layout -------------------------------------------------------------------------------------------
# pump: supply pressure (Pa), regulator spool position (m) and velocity (m/s), control piston position (m) and
# velocity (m/s), control-chamber pressure (Pa)
PS, XR, VR, Y, VY, PUY = 0, 1, 2, 3, 4, 5
NPUMP = 6
# drive: coil current (A), armature angle (rad) and rate (rad/s), pilot pressures p_y1, p_y2 (Pa), spool
# position (m) and velocity (m/s), chamber pressures p_a, p_b (Pa), rod position (m, 0 = retracted) and velocity
I_, PHI, OMG, PY1, PY2, XS, VS, PA, PB, Z, V = range(11)
NDRV = 11
# pressure states floored at the cavitation limit, per drive (relative to the drive block)
DRIVE_PRESSURES = (PY1, PY2, PA, PB)

# --- global parameters G[...] ---------------------------------------------------------------------------------
# fluid: bulk modulus, tank and cavitation pressure, laminar transition pressure of the orifice law (Pa)
# pump (4.1)-(4.2): geometric flow at full angle (m^3/s), leakage (m^3/(s Pa)), swashplate radius (m), control
#   stroke (m), full angle (rad)
# regulator spool (4.5): mass, damping, measuring area, spring, edge flow gain, lap, opening smoothing, stop, bleed
# control piston (4.6): area, mass, damping, spring, preload, resistance, chamber volume, stop stiffness
# relief valve: cracking pressure, gain; supply line (4.3)-(4.4): volume, bulk modulus; regulator stop stiffness
# switches: fidelity (0 full, 1 reduced), coil mode (0 current-controlled, 1 voltage, paper (2.1)), valve type (the
#   code of exo_mj.hydraulics.valves.VALVE_TYPES: 0 nozzle-flapper, 1 direct drive)
# make-up (anti-cavitation) check valves from the return line into every cylinder chamber: fitted (0/1), cracking
#   pressure drop (Pa), drop at full poppet lift (Pa), flow gain at full lift (m^3/s per sqrt(Pa))
(G_BETA, G_PT, G_PCAV, G_DPLAM,
 G_QGEO, G_PLEAK, G_RSW, G_YMAX, G_GMAX,
 G_MR, G_BR, G_FR, G_CR, G_KR, G_LAPR, G_EPSR, G_XRSTOP, G_KBLEED,
 G_AUY, G_MUY, G_BUY, G_CUY, G_P0UY, G_PPO, G_VUY, G_KSTOPY,
 G_PRELIEF, G_KRELIEF, G_VLINE, G_BETALINE, G_KSTOPR,
 G_FIDELITY, G_COILMODE, G_VALVE,
 G_MKUP, G_MKCRACK, G_MKFULL, G_MKK,
 G_PRV, G_PRSET, G_PRFULL, G_PRK, NG) = range(43)

# --- per-drive parameters D[i, ...] ---------------------------------------------------------------------------
# coil (2.1)-(2.2): resistance, inductance, back-EMF factor, current-loop time constant
# armature/flapper (2.3): torque constant, stiffness, inertia, damping, flapper length, feedback arm, feedback
#   stiffness, nozzle jet force area, flapper stop stiffness
# pilot (2.4): inlet flow gain, nozzle flow gain, null gap h0, gap smoothing, spool-end chamber volume
# spool (2.5): end area, mass, damping, spring, Coulomb friction, stop position, stop stiffness
# main stage: edge flow gain, underlap, opening smoothing, flow-force factor
# reduced valve: time constant at the reference pressure, reference pressure, rated stroke, rated current
# cylinder (2.6), (3.1): areas A/B, dead volumes A/B, stroke, viscous and Coulomb friction, friction velocity,
#   leakage, end-stop stiffness and damping
# amplifier (Fig. 10): position gain, velocity feed-forward gain, current saturation; acceleration feed-forward as a
#   lead time (s; 0 in the paper's amplifier, the valve type's pack sets it)
# valve-type block: NVT parameters that a valve type other than the nozzle-flapper reads in its own way (its pack
#   function in exo_mj.hydraulics.valves writes them, its component names them)
(D_R, D_L, D_CL, D_TAUC, D_KT, D_CARM, D_JA, D_BA, D_LF, D_LOC, D_KW, D_ANHD, D_KFSTOP,
 D_KAP, D_KC, D_H0, D_EPSH, D_VC, D_AS, D_MS, D_BS, D_CS, D_FCS, D_XSTOP, D_KSSTOP,
 D_KV, D_U0, D_EPSX, D_KFF, D_TAUV, D_PREF, D_XRATED, D_IN,
 D_AA, D_AB, D_V0A, D_V0B, D_STROKE, D_BV, D_FC, D_VF, D_CLEAK, D_KSTOP, D_BSTOP,
 D_KP, D_KVFF, D_ISAT, D_TAFF, D_VT, ND) = (*range(49), 48 + 8)
NVT = ND - D_VT

# --- global inputs S[...] (may change between body steps) -----------------------------------------------------
# S_PSET: pressure setpoint (Pa); S_T0: time origin of the reference and load ramps (s);
# S_QLOAD: an ideal extra flow drawn from the supply line (m^3/s), for pump test benches
S_PSET, S_T0, S_QLOAD, NS = 0, 1, 2, 3

# --- per-drive inputs U[i, ...] -------------------------------------------------------------------------------
# reference z_ref(t) = c0 + c1 (t - t0) + a sin(w t + ph); load P_eo(t) = l0 + l1 (t - t0) + la sin(lw t + lph);
# U_ABIAS: rod acceleration bias (m/s^2); U_IBIAS: bias current (A); U_KPON: gain factor of the position loop (1 closes
# it at its design gains, 0 opens it; the load-sensing law's flow compensation scales it); U_C2: the reference's
# acceleration beyond its sine part (m/s^2, fed forward only: body runs set it from the planned table, 0 elsewhere)
(U_C0, U_C1, U_A, U_W, U_PH, U_L0, U_L1, U_LA, U_LW, U_LPH, U_ABIAS, U_IBIAS, U_KPON, U_C2, NU) = range(15)

# --- per-drive outputs O[i, ...] ------------------------------------------------------------------------------
# forces (N): net force on the body, pressure force, friction, net force in the rod equation; flows (m^3/s):
# into A, into B through the valve's edges, from the supply, pilot; demanded current (A), reference position (m)
# and velocity (m/s); powers (W): useful, its positive part, the four metering edges, pilot, leakage, compression,
# friction; O_QMUA, O_QMUB: make-up flow from the return line into A and B (m^3/s); O_PMU: its power term in the
# ledger (W, -(p_a q_mu,a + p_b q_mu,b), see model._drive_outputs); O_QPRA, O_QPRB: port-relief flow from A and B
# to the return line (m^3/s); O_PPR: its power term in the ledger (W, p_a q_pr,a + p_b q_pr,b)
(O_FNET, O_FP, O_FFRIC, O_FROD, O_QA, O_QB, O_QSUP, O_QPILOT, O_ID, O_ZREF, O_VREF,
 O_PUSE, O_PUSEPOS, O_PPA, O_PAT, O_PPB, O_PBT, O_PPILOT, O_PLEAK, O_PCOMP, O_PFRIC, O_QMUA, O_QMUB, O_PMU,
 O_QPRA, O_QPRB, O_PPR, NO) = range(28)
# --- global outputs OG[...] -----------------------------------------------------------------------------------
# flows (m^3/s): pump, geometric, regulator inlet, relief; swashplate angle (rad); powers (W): pump, supply-line
# compression, relief, regulator, control-chamber compression, external flow load
(OG_QPUMP, OG_QGEO, OG_GAMMA, OG_QREG, OG_QRELIEF,
 OG_PPUMP, OG_PCOMPSUP, OG_PRELIEF, OG_PREG, OG_PCOMPREG, OG_PLOAD, NOG) = range(12)
