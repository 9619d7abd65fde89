"""sff_jax: a JAX-accelerated, differentiable trajectory optimiser for satellite formation flying.

Importing `sff_jax` turns on JAX's float64 mode (`jax_enable_x64`): every computation in this
package is float64 and position errors of 1e-9 km must be representable. This is announced here
and in the README because it is process-wide. It also asks XLA:CPU to compile small loops as
single functions and to prefer 512-bit vectors (see `sff_jax._xla_flags`; opt out with
`SFF_JAX_KEEP_XLA_FLAGS=1`).
"""

from ._xla_flags import configure_xla_flags as _configure_xla_flags

_configure_xla_flags()

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._baseline import solve_fsdre as solve_fsdre
from ._baseline import solve_lqr as solve_lqr
from ._baseline import solve_sdre as solve_sdre
from ._care import CareSolution as CareSolution
from ._care import lqr_gain as lqr_gain
from ._care import relative_residual as care_relative_residual  # noqa: F401
from ._care import solve_care as solve_care
from ._care import solve_lyapunov as solve_lyapunov
from ._chapter8 import CASES as CHAPTER8_CASES  # noqa: F401
from ._chapter8 import chapter8_comparison as chapter8_comparison
from ._compile_cache import enable_compilation_cache as enable_compilation_cache
from ._constants import J2_EARTH as J2_EARTH
from ._constants import MU_EARTH_KM3_S2 as MU_EARTH_KM3_S2
from ._constants import MU_THESIS_KM3_S2 as MU_THESIS_KM3_S2
from ._constants import R_EARTH_KM as R_EARTH_KM
from ._fsdre import FiniteSDRE as FiniteSDRE
from ._fsdre import finite_sdre as finite_sdre
from ._grad_check import GradientCheck as GradientCheck
from ._grad_check import check_gradient as check_gradient
from ._grad_keys import GRAD_KEYS as GRAD_KEYS
from ._grad_keys import params_with as params_with
from ._grad_report import solve_gradient as solve_gradient
from ._gradients import DifferentiableSolution as DifferentiableSolution
from ._gradients import SolveConfig as SolveConfig
from ._gradients import differentiable_solve as differentiable_solve
from ._gravity import j2_acceleration as j2_acceleration
from ._gravity import two_body_acceleration as two_body_acceleration
from ._hill_models import differential_j2_acceleration as differential_j2_acceleration
from ._hill_models import hcw as hcw
from ._hill_models import j2 as j2
from ._hill_models import kepler as kepler
from ._hill_models import keplerian_chief as keplerian_chief
from ._kepler import elements_to_rv as elements_to_rv
from ._kepler import rv_to_elements as rv_to_elements
from ._kepler import solve_kepler as solve_kepler
from ._kepler import true_anomaly_at as true_anomaly_at
from ._lqr import LQRTracker as LQRTracker
from ._lqr import TrackingTarget as TrackingTarget
from ._lqr import hcw_matrix as hcw_matrix
from ._lqr import lqr_tracker as lqr_tracker
from ._lqr import tracking_target as tracking_target
from ._lqr_nn import LQRNNRun as LQRNNRun
from ._lqr_nn import LQRNNSettings as LQRNNSettings
from ._lqr_nn import default_settings as default_lqr_nn_settings  # noqa: F401
from ._lqr_nn import simulate_lqr_nn as simulate_lqr_nn
from ._lqr_nn import solve_lqr_nn as solve_lqr_nn
from ._models import HCW as HCW
from ._models import MODELS as MODELS
from ._models import DifferentialJ2 as DifferentialJ2
from ._models import InertialTruth as InertialTruth
from ._models import Kepler as Kepler
from ._models import Model as Model
from ._models import get_model as get_model
from ._nn_costate import RBFNetwork as RBFNetwork
from ._nn_identifier import IdentifierGains as IdentifierGains
from ._nn_lyapunov import LyapunovCheck as LyapunovCheck
from ._nn_lyapunov import lyapunov_check as lyapunov_check
from ._params import DynamicsParams as DynamicsParams
from ._params import RelativeOrbitParams as RelativeOrbitParams
from ._params import ScenarioParams as ScenarioParams
from ._presets import DEFAULT_SCENARIO as DEFAULT_SCENARIO
from ._presets import PRESETS as PRESETS
from ._presets import get_scenario as get_scenario
from ._relative_orbit import initial_state as initial_state
from ._relative_orbit import relative_orbit_rate as relative_orbit_rate
from ._relative_orbit import relative_orbit_state as relative_orbit_state
from ._relative_orbit import target_state as target_state
from ._scenario import ChiefElements as ChiefElements
from ._scenario import PlantOverride as PlantOverride
from ._scenario import RelativeOrbit as RelativeOrbit
from ._scenario import Scenario as Scenario
from ._scenario import ScenarioError as ScenarioError
from ._scenario_file import load_scenario as load_scenario
from ._scenario_file import scenario_from_mapping as scenario_from_mapping
from ._scenario_file import scenario_to_toml as scenario_to_toml
from ._sdc import HILL_B as HILL_B
from ._sdc import psi as psi
from ._sdc import sdc_matrix as sdc_matrix
from ._sdc import sdc_method1 as sdc_method1
from ._sdc import sdc_method2 as sdc_method2
from ._sdre import SDRETracker as SDRETracker
from ._sdre import sdre_tracker as sdre_tracker
from ._sdre import settling_time as settling_time
from ._simulate import Integrator as Integrator
from ._simulate import Trajectory as Trajectory
from ._simulate import propagate as propagate
from ._simulate import simulate as simulate
from ._simulate import simulate_controller as simulate_controller
from ._simulate import simulate_feedback as simulate_feedback
from ._solution import Solution as Solution
from ._solve import METHODS as METHODS
from ._solve import solve as solve
from ._status import Status as Status
from ._sweep import read_sweep as read_sweep
from ._sweep import run_sweep as run_sweep
from ._sweep import sweep_table as sweep_table
from ._truth import truth as truth
from ._truth import truth_initial_state as truth_initial_state
from ._truth import truth_to_hill as truth_to_hill

__version__ = "0.1.0"
