"""Physical constants (docs/conventions.md, constants). Units: km, s."""

MU_EARTH_KM3_S2 = 398600.4418
"""Earth's gravitational parameter μ, km³/s² (default)."""

MU_THESIS_KM3_S2 = 398601.0
"""μ used by the thesis presets, km³/s²."""

R_EARTH_KM = 6378.137
"""Earth's equatorial radius R_E, km."""

J2_EARTH = 1.08263e-3
"""Earth's second zonal harmonic J2 (docs/conventions.md, erratum 7: the thesis prints two values;
this is the one)."""
