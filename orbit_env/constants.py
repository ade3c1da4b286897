"""Physical constants, in the project's one unit system: km, s, rad, km/s^2.

Each constant names its source. The physics never converts units internally; normalization for
learning happens only at the observation/action boundary of the environment.
"""

#: Earth's gravitational parameter GM, km^3/s^2. Source: EGM96 / WGS 84 value
#: 3.986004418e14 m^3/s^2 (NIMA TR8350.2, 3rd ed., 2000, Table 3.1); the IERS Conventions (2010)
#: give the same number (TT-compatible), and it is the value poliastro and Vallado use.
MU_EARTH: float = 398600.4418

#: Standard acceleration of gravity g0, km/s^2. Source: 3rd CGPM (1901), exactly 9.80665 m/s^2.
#: The paper bounds thrust in units of g ("1/10 g and 1 g (9.8 m/s^2)"); we use the exact standard
#: value, which differs from the paper's rounded 9.8 m/s^2 by 0.07 %.
G0: float = 9.80665e-3

#: Earth's equatorial radius, km. Source: WGS 84 semi-major axis a = 6378137 m (NIMA TR8350.2).
#: Used as the crash radius: a trajectory that reaches it has hit the Earth.
R_EARTH: float = 6378.137
