"""Canonical scenario presets (docs/scenario-file.md, presets): the thesis' experiments by name.

Every thesis preset uses μ = 398601 km³/s², ν₀ = 10°, Ω = ω = 0, Δt = 1 s.
"""

from sff_jax._common.constants import MU_THESIS_KM3_S2
from sff_jax._scenario.scenario import ChiefElements, PlantOverride, RelativeOrbit, Scenario

DEFAULT_SCENARIO = "thesis-mpsp-ecc"
"""The scenario the CLI uses when none is named."""


def _chief(a_km: float, e: float, i_deg: float = 0.0) -> ChiefElements:
    return ChiefElements(a_km=a_km, e=e, i_deg=i_deg, raan_deg=0.0, argp_deg=0.0, nu0_deg=10.0)


def _orbit(rho_km: float, theta_deg: float, m: float) -> RelativeOrbit:
    return RelativeOrbit(rho_km=rho_km, theta_deg=theta_deg, a_km=0.0, b_km=0.0, m=m, n=0.0)


def _thesis(name: str, chief: ChiefElements, initial: RelativeOrbit, final: RelativeOrbit,
            tf_s: float, notes: str, **extra) -> Scenario:
    return Scenario(chief=chief, initial=initial, final=final, tf_s=tf_s, dt_s=1.0,
                    mu_km3_s2=MU_THESIS_KM3_S2, name=name, notes=notes, **extra)


def _build() -> dict[str, Scenario]:
    small, ten = _orbit(1.0, 45.0, 1.0), _orbit(10.0, 60.0, 1.5)
    half, five = _orbit(0.5, 45.0, 1.0), _orbit(5.0, 60.0, 1.5)
    fsdre_i, fsdre_f = _orbit(10.0, 5.0, 1.0), _orbit(100.0, 35.0, 1.5)
    presets = [
        _thesis("thesis-lqr-circ", _chief(10000.0, 0.0), small, ten, 4000.0,
                "ch. 4, label STATE_ERROR_LQR (circular chief)"),
        _thesis("thesis-lqr-ecc", _chief(10000.0, 0.15), small, ten, 4000.0,
                "ch. 4, label STATE_ERROR_LQR (eccentric chief)"),
        _thesis("thesis-sdre-inf", _chief(10000.0, 0.15), _orbit(5.0, 45.0, 1.0),
                _orbit(25.0, 60.0, 1.5), 4000.0, "ch. 5, labels COMP_R, STATE_ERROR_SDC"),
        _thesis("thesis-fsdre-e0", _chief(10000.0, 0.0), fsdre_i, fsdre_f, 2000.0,
                "ch. 5, label SDC_COMP_TABLE, e = 0"),
        _thesis("thesis-fsdre-e005", _chief(10000.0, 0.05), fsdre_i, fsdre_f, 2000.0,
                "ch. 5, label SDC_COMP_TABLE, e = 0.05"),
        _thesis("thesis-fsdre-e015", _chief(10000.0, 0.15), fsdre_i, fsdre_f, 2000.0,
                "ch. 5, label SDC_COMP_TABLE, e = 0.15"),
        _thesis("thesis-mpsp-circ", _chief(10000.0, 0.0), half, five, 2000.0,
                "ch. 6, label table:1 (circular chief)"),
        _thesis("thesis-mpsp-ecc", _chief(10000.0, 0.15), half, five, 2000.0,
                "ch. 6, label table:1 (eccentric chief)"),
        _thesis("thesis-mpsp-100km", _chief(10000.0, 0.0), half, _orbit(100.0, 60.0, 1.5),
                2000.0, "ch. 6, label table:100Km_state"),
        _thesis("thesis-mpsp-j2", _chief(10000.0, 0.15, 60.0), half, five, 2000.0,
                "ch. 6, label table:COMP_J2, J2 on", j2=True),
        _thesis("thesis-gmpsp-j2", _chief(10000.0, 0.1, 60.0), _orbit(10.0, 45.0, 1.0),
                _orbit(2.5, 60.0, 1.5), 2000.0, "ch. 7, label table:COMP_GMPSP, J2 on", j2=True),
        _thesis("thesis-lqrnn", _chief(10000.0, 0.0), half, five, 2000.0,
                "ch. 8, label Initial_condition_OMLQR, J2 on; controller model circular "
                "a = 10000 km, plant a = 11114.51658 km, e = 0.5 (perigee below the Earth's "
                "surface, allowed here as in the thesis)",
                j2=True, plant=PlantOverride(a_km=11114.51658, e=0.5, j2=True),
                allow_subsurface_perigee=True),
        _thesis("lqrnn-physical", _chief(10000.0, 0.0), half, five, 4000.0,
                "like thesis-lqrnn with a chief above the Earth's surface: controller model "
                "circular a = 10000 km, plant a = 11114.51658 km (the thesis' 10% error), "
                "e = 0.05, J2 on; t_f = 4000 s so that the LQR's own transient (2.6 m at "
                "2000 s) has decayed and the terminal error measures the model error",
                j2=True, plant=PlantOverride(a_km=11114.51658, e=0.05, j2=True)),
    ]
    return {s.name: s for s in presets}


PRESETS: dict[str, Scenario] = _build()
"""Every preset (docs/scenario-file.md, presets) by its canonical name."""


def get_scenario(name: str) -> Scenario:
    """The preset called `name`; `KeyError` with the list of names otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}: choose one of {', '.join(PRESETS)}") from None
