"""The thesis' published numbers, by table label, and the figures of ours that the README and
the notebooks state beside them.

`THESIS` holds the thesis' tables as printed (terminal errors X(t_f) − X*(t_f) in the Hill
order x, ẋ, y, ẏ, z, ż, km and km/s; efforts and settling times as the text gives them). The
notebooks print the thesis' columns from here, so they are typed once.

`PUBLISHED` holds each number of ours that a document states about a thesis comparison: its
value as printed, how it is to be read (`"≈"`: to the printed significant digits, `"≤"`: an
upper bound) and the documents that state it. `tests/test_thesis_tables.py` recomputes every
one and checks it against the value here, and checks that each document still states it as
printed here: a number changed in a document, or here, or in the code that produces it,
fails that test.
"""

from dataclasses import dataclass

THESIS = {
    "STATE_ERROR_LQR": {  # ch. 4, LQR, rho 1 -> 10 km, t_f = 4000 s
        "circular": [0.001619, 6.224e-5, -0.003066, 2.692e-5, -0.006593, -1.039e-5],
        "eccentric": [0.035, -8.923e-4, 0.23, -1.395e-2, 0.3337, -1.696e-2],
    },
    "COMP_R": {  # ch. 5.1, infinite-time SDRE, R = 1e8, 1e9, 1e10, 1e11
        "R": [1e8, 1e9, 1e10, 1e11],
        "settling_s": [1500, 2000, 5000, 7500],
        "control_effort": [4.19e-2, 4.12e-2, 3.58e-2, 3.02e-2],
    },
    "STATE_ERROR_SDC": {  # ch. 5.1, SDRE with SDC Method I and II, e = 0.15
        "Method I": [0.0003, 2.45e-6, -0.00096, -1.47e-6, -0.005931, 9.312e-6],
        "Method II": [0.0085, -5.3e-5, 0.002985, 2.95e-5, -0.0011, -3.013e-5],
    },
    "SDC_COMP_TABLE": {  # ch. 5.2, finite-time SDRE, rho 10 -> 100 km, (preset, SDC method)
        ("thesis-fsdre-e0", 1): [0.1798, 0.0006, -0.1314, 0.00026, -1.226, -0.0015],
        ("thesis-fsdre-e0", 2): [0.3901, 0.00022, -0.477, -0.00051, -1.411, -0.0017],
        ("thesis-fsdre-e005", 1): [0.08, 0.00019, -0.273, 0.000205, -1.389, -0.0014],
        ("thesis-fsdre-e005", 2): [-68.15, -0.0982, -17.35, 0.04, -18.51, -0.01502],
        ("thesis-fsdre-e015", 1): [-1.178, -0.0008, 1.693, 0.005036, 0.80613, 0.0007],
        ("thesis-fsdre-e015", 2): [246.8, -0.0041, -160, -0.4, -28.43, -0.005],
    },
    "table:1": {  # ch. 6, MPSP, eccentric chief e = 0.15, rho 0.5 -> 5 km, t_f = 2000 s (the
        # thesis' second table with this label names the eccentric chief and repeats the
        # SDRE and iteration-10 columns)
        # iteration-wise MPSP terminal errors; iterations 9 and 10 are printed scaled by
        # 1e-3 and 1e-4 in the thesis and are unscaled here
        "LQR guess": [-3.1985, -0.0038, -2.7933, 0.0022, 1.1496, -0.0001],
        "MPSP it. 1": [-3.7777, -0.0028, 3.3318, 0.0030, -0.0634, -0.0001],
        "MPSP it. 3": [-0.9491, -0.0020, 0.1499, 0.0007, -0.0000250, 0.00000024],
        "MPSP it. 5": [-0.0407, -0.0001, -0.0049, 0.0000297, 0.0000012, 0.000000018],
        "MPSP it. 7": [0.0017, 0.0000022, -0.0009, -0.0000011, 0.19e-06, 0.3e-09],
        "MPSP it. 9": [0.2787e-3, 0.0006e-3, -0.0361e-3, -0.0002e-3, -0.41e-07, 0.16e-09],
        "MPSP it. 10": [-0.6386e-4, -0.0015e-4, -0.0150e-4, 0.0004e-4, 0.289e-9, 0.22e-10],
        "SDRE": [-0.0027, 5.129e-06, 0.00593, -5.02e-06, 0.00835, 7.625e-06],
        # "the total control effort ... for SDRE is 76.0195 and MPSP is 69.0704 (km/s²)²"
        "effort SDRE": 76.0195,
        "effort MPSP": 69.0704,
    },
    "table:100Km_state": {  # ch. 6, circular chief, rho 0.5 -> 100 km
        "LQR": [26.166, 0.0305, 10.2913, -0.0151, 1.1628, 0.0009],
        "SDRE": [0.813, 0.001384, 0.217, 0.000434, 0.1271, 0.0006177],
        "MPSP": [-0.0263, -0.0003, -0.2691, -0.0015, 0.0000486, 0.000000128],
    },
    "table:COMP_J2": {  # ch. 6, J2 on, e = 0.15, i = 60 deg, rho 0.5 -> 5 km
        "LQR": [-19.361, -0.008942, 7.727, 5.02e-06, -5, -0.006941],
        "SDRE": [-0.7303, -0.0014, -0.2502, 0.004, 0.5559, 0.0007],
        "MPSP": [7.05e-04, 1.201e-06, 3.45e-04, 1.466e-07, 3.684e-04, 4.827e-07],
    },
    "table:COMP_GMPSP": {  # ch. 7, J2 on, e = 0.1, i = 60 deg, rho 10 -> 2.5 km
        "LQR": [8.321, 0.003919, -0.6062, 0.003616, -0.299, -9.95e-05],
        "SDRE": [0.01204, -1.129e-06, 0.00318, -4.74e-06, 0.006446, -4.6e-06],
        "G-MPSP": [0.0035, -1.326e-06, -0.0002024, 1.289e-06, -0.00428, 8e-06],
    },
    "chapter8 table:1": {  # ch. 8, thesis-lqrnn
        "LQR": [-49.51, -0.04335, 5.665, 0.0445, -44.1, -0.03031],
        "LQR+NN actual": [0.1544, 5.158e-05, 0.007096, -0.00047, -0.047, -9.702e-05],
        "LQR+NN approx": [0.1543, 5.16e-05, 0.006627, -0.000468, -0.047, -9.693e-05],
        "SDRE": [0.04326, 1.56e-05, 0.02603, -1.95e-05, 0.02704, 3.97e-05],
    },
}
"""The thesis' tables as printed, by label (see the module docstring)."""


@dataclass(frozen=True)
class Published:
    """One number of ours as the documents state it."""

    text: str
    """The number exactly as printed (e.g. "5.3e-05", "0.37"); what the documents contain."""
    kind: str
    """"≈": equal to the printed significant digits; "≤": an upper bound."""
    where: tuple[str, ...]
    """The documents (paths in the repository) that state it."""
    what: str
    """What it is, with its unit."""

    @property
    def value(self) -> float:
        return float(self.text)

    def holds(self, measured: float) -> bool:
        """Whether `measured` is this number as printed: rounded to the printed significant
        digits it gives the same text (≈), or it does not exceed it (≤)."""
        if self.kind == "≤":
            return measured <= self.value
        return _same_at_printed_digits(self.text, measured)


def _same_at_printed_digits(text: str, measured: float) -> bool:
    mantissa = text.lower().split("e")[0].lstrip("-")
    digits = len(mantissa.replace(".", "").lstrip("0")) or 1
    return float(f"{measured:.{digits - 1}e}") == float(f"{float(text):.{digits - 1}e}")


NB02 = "notebooks/02_lqr_sdre.ipynb"
NB03 = "notebooks/03_mpsp_gmpsp.ipynb"
README = "README.md"

PUBLISHED = {
    # ch. 4
    "lqr circular |dr_f| km": Published("7.3e-04", "≈", (NB02,),
                                        "LQR, thesis-lqr-circ: truth terminal |Δr| (km)"),
    "lqr eccentric |dr_f| km": Published("0.047", "≈", (NB02,),
                                         "LQR, thesis-lqr-ecc: truth terminal |Δr| (km)"),
    # ch. 5
    "sdre method I |dr_f| km": Published("5.3e-05", "≈", (NB02,),
                                         "SDRE SDC 1, thesis-sdre-inf: terminal |Δr| (km)"),
    "sdre method II |dr_f| km": Published("0.12", "≈", (NB02,),
                                          "SDRE SDC 2, thesis-sdre-inf: terminal |Δr| (km)"),
    "sdre method II printed |dr_f| km": Published(
        "0.067", "≈", (NB02,), "SDRE SDC 2-thesis, thesis-sdre-inf: terminal |Δr| (km)"),
    "fsdre e015 SDC-1 |dr_f| km": Published(
        "6.8e-08", "≈", (NB02,), "finite-time SDRE SDC 1, thesis-fsdre-e015: |Δr| (km)"),
    # ch. 6
    "table:1 fsdre / mpsp effort": Published(
        "1.0037", "≈", (NB03,), "thesis-mpsp-ecc: finite-time SDRE effort / MPSP-RK4 effort"),
    "100km euler |dr_f| km": Published(
        "0.12", "≈", (NB03, README), "MPSP-Euler, thesis-mpsp-100km: truth terminal |Δr| (km)"),
    "j2 hill-model mpsp |dr_f| km": Published(
        "5.7e-03", "≈", (NB03, README),
        "MPSP on model 3, thesis-mpsp-j2: truth terminal |Δr| (km)"),
    "gmpsp-j2 hill-model mpsp |dr_f| km": Published(
        "6.5e-03", "≈", (NB03, README),
        "MPSP on model 3, thesis-gmpsp-j2: truth terminal |Δr| (km)"),
    "j2 presets fsdre |dr_f| km": Published(
        "1e-07", "≤", (NB03,),
        "finite-time SDRE, SDC 1 and 1-j2, both J2 presets: largest truth terminal |Δr| (km)"),
}
"""Our numbers as the documents state them (see the module docstring)."""
