"""Type stub of `sff_jax`: the public names and where they live.

It is also what `sff_jax/__init__.py` reads at run time to import each name on first use
(so `import sff_jax` and the CLI's `--help` start without JAX).
"""

from sff_jax._autodiff.check import GradientCheck as GradientCheck
from sff_jax._autodiff.check import check_gradient as check_gradient
from sff_jax._autodiff.implicit import AbstractAdjoint as AbstractAdjoint
from sff_jax._autodiff.implicit import ImplicitAdjoint as ImplicitAdjoint
from sff_jax._autodiff.implicit import UnrolledAdjoint as UnrolledAdjoint
from sff_jax._autodiff.report import solve_gradient as solve_gradient
from sff_jax._batch.sweep import read_sweep as read_sweep
from sff_jax._batch.sweep import run_sweep as run_sweep
from sff_jax._batch.sweep import sweep_table as sweep_table
from sff_jax._batch.sweep_dir import SweepError as SweepError
from sff_jax._common.constants import J2_EARTH as J2_EARTH
from sff_jax._common.constants import MU_EARTH_KM3_S2 as MU_EARTH_KM3_S2
from sff_jax._common.constants import MU_THESIS_KM3_S2 as MU_THESIS_KM3_S2
from sff_jax._common.constants import R_EARTH_KM as R_EARTH_KM
from sff_jax._common.status import Status as Status
from sff_jax._control.care import solve_care as solve_care
from sff_jax._control.lqr import hcw_matrix as hcw_matrix
from sff_jax._control.lqr import lqr_tracker as lqr_tracker
from sff_jax._control.lqr import tracking_target as tracking_target
from sff_jax._control.lqr_nn.controller import LQRNNSettings as LQRNNSettings
from sff_jax._control.lqr_nn.controller import default_settings as default_lqr_nn_settings
from sff_jax._control.lqr_nn.controller import simulate_lqr_nn as simulate_lqr_nn
from sff_jax._control.lqr_nn.lyapunov import lyapunov_check as lyapunov_check
from sff_jax._control.sdc import HILL_B as HILL_B
from sff_jax._control.sdc import SDC_FORMS as SDC_FORMS
from sff_jax._control.sdc import sdc_matrix as sdc_matrix
from sff_jax._control.sdre import sdre_tracker as sdre_tracker
from sff_jax._dynamics.discrete import DiscreteMap as DiscreteMap
from sff_jax._dynamics.gravity import j2_acceleration as j2_acceleration
from sff_jax._dynamics.gravity import relative_j2_acceleration as relative_j2_acceleration
from sff_jax._dynamics.gravity import two_body_acceleration as two_body_acceleration
from sff_jax._dynamics.kepler import elements_to_rv as elements_to_rv
from sff_jax._dynamics.kepler import rv_to_elements as rv_to_elements
from sff_jax._dynamics.kepler import solve_kepler as solve_kepler
from sff_jax._dynamics.kepler import true_anomaly_at as true_anomaly_at
from sff_jax._dynamics.model import HCW as HCW
from sff_jax._dynamics.model import MODELS as MODELS
from sff_jax._dynamics.model import DifferentialJ2 as DifferentialJ2
from sff_jax._dynamics.model import InertialTruth as InertialTruth
from sff_jax._dynamics.model import Kepler as Kepler
from sff_jax._dynamics.model import Model as Model
from sff_jax._dynamics.model import get_model as get_model
from sff_jax._dynamics.simulate import Trajectory as Trajectory
from sff_jax._dynamics.simulate import propagate as propagate
from sff_jax._dynamics.simulate import simulate as simulate
from sff_jax._dynamics.simulate import simulate_controller as simulate_controller
from sff_jax._dynamics.simulate import simulate_feedback as simulate_feedback
from sff_jax._dynamics.truth import truth_initial_state as truth_initial_state
from sff_jax._dynamics.truth import truth_to_hill as truth_to_hill
from sff_jax._guidance.draws import run_key as run_key
from sff_jax._guidance.flight import Flight as Flight
from sff_jax._guidance.flight import Guidance as Guidance
from sff_jax._guidance.flight import fly as fly
from sff_jax._guidance.floor import navigation_floor as navigation_floor
from sff_jax._guidance.monte_carlo import guide_summary as guide_summary
from sff_jax._guidance.monte_carlo import read_guide as read_guide
from sff_jax._guidance.monte_carlo import run_guide as run_guide
from sff_jax._guidance.smooth import smooth_quantile as smooth_quantile
from sff_jax._runtime.compile_cache import enable_compilation_cache as enable_compilation_cache
from sff_jax._runtime.environment import environment as environment
from sff_jax._scenario.keys import SCENARIO_KEYS as SCENARIO_KEYS
from sff_jax._scenario.keys import params_with as params_with
from sff_jax._scenario.params import ControlLimits as ControlLimits
from sff_jax._scenario.params import DynamicsParams as DynamicsParams
from sff_jax._scenario.params import ErrorParams as ErrorParams
from sff_jax._scenario.params import ObjectiveParams as ObjectiveParams
from sff_jax._scenario.params import RelativeOrbitParams as RelativeOrbitParams
from sff_jax._scenario.params import ScenarioParams as ScenarioParams
from sff_jax._scenario.presets import PRESETS as PRESETS
from sff_jax._scenario.presets import get_scenario as get_scenario
from sff_jax._scenario.relative_orbit import initial_state as initial_state
from sff_jax._scenario.relative_orbit import relative_orbit_state as relative_orbit_state
from sff_jax._scenario.relative_orbit import target_state as target_state
from sff_jax._scenario.scenario import ERROR_KEYS as ERROR_KEYS
from sff_jax._scenario.scenario import ChiefElements as ChiefElements
from sff_jax._scenario.scenario import Errors as Errors
from sff_jax._scenario.scenario import Limits as Limits
from sff_jax._scenario.scenario import Objective as Objective
from sff_jax._scenario.scenario import PlantOverride as PlantOverride
from sff_jax._scenario.scenario import RelativeOrbit as RelativeOrbit
from sff_jax._scenario.scenario import Scenario as Scenario
from sff_jax._scenario.scenario import ScenarioError as ScenarioError
from sff_jax._scenario.toml_file import load_scenario as load_scenario
from sff_jax._scenario.toml_file import scenario_from_mapping as scenario_from_mapping
from sff_jax._scenario.toml_file import scenario_to_toml as scenario_to_toml
from sff_jax._scoring.solution import Solution as Solution
from sff_jax._solve.solvers import FATROP as FATROP
from sff_jax._solve.solvers import GMPSP as GMPSP
from sff_jax._solve.solvers import IPOPT as IPOPT
from sff_jax._solve.solvers import LQR as LQR
from sff_jax._solve.solvers import LQRNN as LQRNN
from sff_jax._solve.solvers import MPSP as MPSP
from sff_jax._solve.solvers import SDRE as SDRE
from sff_jax._solve.solvers import AbstractSolver as AbstractSolver
from sff_jax._solve.solvers import FiniteSDRE as FiniteSDRE
from sff_jax._solve.solvers import solve as solve
from sff_jax._version import __version__ as __version__

__all__ = [
    # solving
    "solve", "Solution", "Status", "AbstractSolver", "MPSP", "GMPSP", "LQR", "SDRE",
    "FiniteSDRE", "LQRNN", "IPOPT", "FATROP", "AbstractAdjoint", "ImplicitAdjoint",
    "UnrolledAdjoint",
    # models and simulation
    "Model", "HCW", "Kepler", "DifferentialJ2", "InertialTruth", "MODELS", "get_model",
    "DiscreteMap", "simulate", "simulate_feedback", "simulate_controller", "propagate",
    "Trajectory", "truth_initial_state", "truth_to_hill",
    # scenarios
    "Scenario", "ChiefElements", "RelativeOrbit", "PlantOverride", "Limits", "Objective",
    "ObjectiveParams", "ScenarioError",
    "ScenarioParams", "DynamicsParams", "RelativeOrbitParams", "ControlLimits", "PRESETS",
    "get_scenario", "load_scenario", "scenario_from_mapping", "scenario_to_toml", "SCENARIO_KEYS",
    "params_with", "initial_state", "target_state", "relative_orbit_state",
    # orbits, gravity, constants
    "elements_to_rv", "rv_to_elements", "solve_kepler", "true_anomaly_at",
    "two_body_acceleration", "j2_acceleration", "relative_j2_acceleration", "MU_EARTH_KM3_S2",
    "MU_THESIS_KM3_S2", "R_EARTH_KM", "J2_EARTH",
    # control building blocks
    "solve_care", "hcw_matrix", "lqr_tracker", "tracking_target", "sdre_tracker", "sdc_matrix",
    "HILL_B", "SDC_FORMS",
    "LQRNNSettings", "default_lqr_nn_settings", "simulate_lqr_nn", "lyapunov_check",
    # guidance under errors
    "fly", "Guidance", "Flight", "Errors", "ErrorParams", "ERROR_KEYS", "run_key",
    "run_guide", "read_guide", "guide_summary", "navigation_floor", "smooth_quantile",
    # gradients
    "check_gradient", "GradientCheck", "solve_gradient",
    # sweeps and runtime
    "run_sweep", "read_sweep", "sweep_table", "SweepError", "enable_compilation_cache",
    "environment",
]
