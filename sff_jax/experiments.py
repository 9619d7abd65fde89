"""Studies built on the library, outside its core: the chapter-8 comparison table, the optax
design study of the final phase (notebooks 05 and 06), and the thesis' published tables beside
the numbers of ours the documents state (`THESIS`, `PUBLISHED`)."""

from sff_jax._experiments.chapter8 import CASES as CHAPTER8_CASES
from sff_jax._experiments.chapter8 import chapter8_comparison
from sff_jax._experiments.design import PhaseDesign, grid_final_phase, optimise_final_phase
from sff_jax._experiments.thesis_tables import PUBLISHED, THESIS, Published

__all__ = ["CHAPTER8_CASES", "chapter8_comparison", "PhaseDesign", "grid_final_phase",
           "optimise_final_phase", "THESIS", "PUBLISHED", "Published"]
