"""The chapter-8 comparison (thesis table "table:1" of chapter 8) on any scenario with a
`[plant]` section: the nominal LQR and LQR + NN on the real plant against an SDRE that knows
the real plant's chief, plus the nominal LQR on its own exact model (what the LQR achieves when
there is no model error at all)."""

import equinox as eqx

from sff_jax._control.closed_loop import solve_lqr, solve_sdre
from sff_jax._control.lqr_nn.controller import LQRNNSettings, default_settings, solve_lqr_nn
from sff_jax._scenario.scenario import Scenario
from sff_jax._scoring.solution import Solution

CASES = {
    "lqr": "LQR (nominal model), actual plant",
    "lqr_nn": "LQR + NN, actual plant",
    "lqr_nn_thesis": "LQR + NN with the thesis' printed costate posing, actual plant",
    "sdre_known": "SDRE knowing the real chief and J2 (SDC form 1-j2), actual plant",
    "lqr_exact_model": "LQR on its own nominal HCW model (no model error)",
}
"""The comparison's cases and what each is."""


def chapter8_comparison(scenario: Scenario,
                        settings: LQRNNSettings | None = None) -> dict[str, Solution]:
    """Solve every case of `CASES` on `scenario` (truth plant unless stated). For
    `lqr_exact_model` the plant is the design model itself (HCW of the design chief), and its
    `predicted_terminal_error` is the one to read."""
    p = scenario.params()
    nominal = eqx.tree_at(lambda q: q.plant, p, p.dynamics)
    thesis = default_settings(p, posing="thesis") if settings is None else \
        eqx.tree_at(lambda s: s.posing, settings, "thesis")
    return {
        "lqr": solve_lqr(p),
        "lqr_nn": solve_lqr_nn(p, settings=settings),
        "lqr_nn_thesis": solve_lqr_nn(p, settings=thesis),
        "sdre_known": solve_sdre(p, design="plant", sdc="1-j2"),
        "lqr_exact_model": solve_lqr(nominal, model="hcw"),
    }
