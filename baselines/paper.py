"""The numbers Lee & Cochran (1997) print, kept as references to compare with, never as outputs.

Each value cites where it is printed. Where a printed value is inconsistent with the paper's own
data, the README says so and why; the value here stays as printed.
"""

#: Table 1: the Lambert orbit of Example 1 (t_f printed as 2782.0 s).
TABLE1_LAMBERT = {
    "a_km": 7078.0,
    "e": 0.042581,
    "nu1_deg": 5.6684,
    "nu2_deg": 174.64,
    "t_f_s": 2782.0,
}

#: Table 3 (Example 1) and Section VI text (Example 2): total delta-V of each method, km/s.
PRINTED_DELTA_V = {
    "paper-leo": {"impulsive": 0.321066, "min_energy": 0.489265, "fbl_lq": 0.430523, "sliding_mode": 0.338109},
    "paper-geo": {"impulsive": 1.368, "sliding_mode": 1.383},
}
