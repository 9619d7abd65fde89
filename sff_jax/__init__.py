"""sff_jax: a JAX-accelerated, differentiable trajectory optimiser for satellite formation flying.

Importing `sff_jax` turns on JAX's float64 mode (`jax_enable_x64`): every computation in this
package is float64 and position errors of 1e-9 km must be representable. This is announced here
and in the README because it is process-wide.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._constants import (  # noqa: E402
    J2_EARTH as J2_EARTH,
    MU_EARTH_KM3_S2 as MU_EARTH_KM3_S2,
    MU_THESIS_KM3_S2 as MU_THESIS_KM3_S2,
    R_EARTH_KM as R_EARTH_KM,
)
from ._gravity import (  # noqa: E402
    j2_acceleration as j2_acceleration,
    two_body_acceleration as two_body_acceleration,
)
from ._hill_models import (  # noqa: E402
    differential_j2_acceleration as differential_j2_acceleration,
    hcw as hcw,
    j2 as j2,
    kepler as kepler,
    keplerian_chief as keplerian_chief,
)
from ._kepler import (  # noqa: E402
    elements_to_rv as elements_to_rv,
    solve_kepler as solve_kepler,
    true_anomaly_at as true_anomaly_at,
)
from ._models import (  # noqa: E402
    HCW as HCW,
    MODELS as MODELS,
    DifferentialJ2 as DifferentialJ2,
    InertialTruth as InertialTruth,
    Kepler as Kepler,
    Model as Model,
    get_model as get_model,
)
from ._params import (  # noqa: E402
    DynamicsParams as DynamicsParams,
    RelativeOrbitParams as RelativeOrbitParams,
    ScenarioParams as ScenarioParams,
)
from ._presets import (  # noqa: E402
    DEFAULT_SCENARIO as DEFAULT_SCENARIO,
    PRESETS as PRESETS,
    get_scenario as get_scenario,
)
from ._relative_orbit import (  # noqa: E402
    initial_state as initial_state,
    relative_orbit_state as relative_orbit_state,
    target_state as target_state,
)
from ._scenario import (  # noqa: E402
    ChiefElements as ChiefElements,
    PlantOverride as PlantOverride,
    RelativeOrbit as RelativeOrbit,
    Scenario as Scenario,
    ScenarioError as ScenarioError,
)
from ._scenario_file import (  # noqa: E402
    load_scenario as load_scenario,
    scenario_from_mapping as scenario_from_mapping,
    scenario_to_toml as scenario_to_toml,
)
from ._simulate import (  # noqa: E402
    Trajectory as Trajectory,
    propagate as propagate,
    simulate as simulate,
    simulate_feedback as simulate_feedback,
)
from ._truth import (  # noqa: E402
    truth as truth,
    truth_initial_state as truth_initial_state,
    truth_to_hill as truth_to_hill,
)

__version__ = "0.1.0"
