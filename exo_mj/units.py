"""Unit conversions used only at input/output edges. Everything inside exo_mj is SI."""

BAR = 1.0e5  # Pa per bar
LPM = 1.0e-3 / 60.0  # m^3/s per litre per minute
MM = 1.0e-3  # m per mm
CM3 = 1.0e-6  # m^3 per cm^3
RPM = 2.0 * 3.141592653589793 / 60.0  # rad/s per rev/min
MA = 1.0e-3  # A per mA


def bar(p_pa):
    """Pa -> bar."""
    return p_pa / BAR


def lpm(q_m3s):
    """m^3/s -> l/min."""
    return q_m3s / LPM
