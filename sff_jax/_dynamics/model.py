"""The four dynamics models (docs/models.md) behind one interface.

A `Model` is a stateless `equinox.Module` (so it can be passed through `eqx.filter_jit` as a
static argument) bundling a vector field `f(t, x, U, params)` on its own state with the maps
between that state and the Hill state. For the Hill-frame models the maps are the identity.
"""

from typing import ClassVar

import equinox as eqx

from sff_jax._common.custom_types import Array, Control, HillState, ScalarLike
from sff_jax._dynamics.hill_models import (
    hcw,
    hcw_acceleration_components,
    j2_field,
    kepler_acceleration_components,
    kepler_field,
    keplerian_chief,
)
from sff_jax._dynamics.truth import truth, truth_initial_state, truth_to_hill, truth_with_hill
from sff_jax._scenario.params import DynamicsParams


class Model(eqx.Module):
    """A dynamics model: vector field on its own state plus maps to and from the Hill state.

    Subclass it to write your own: implement `field(chief, x, U, params)` (and `chief(t,
    params)` for a state-independent, time-dependent part such as a Keplerian chief), and
    `initial_state` / `to_hill` when the model's state is not the Hill state. Parameters of
    the model's own (a drag coefficient) are dataclass fields: JAX arrays among them are pytree
    leaves, so solves vmap over them and differentiate with respect to them. Every solver,
    simulator and sweep takes such a model (docs/user-models.md).
    """

    name: ClassVar[str] = "custom"
    """Short name (the CLI's `--model` for the built-in models)."""
    state_dim: ClassVar[int] = 6
    """Length of the model's own state vector."""
    description: ClassVar[str] = "a user-written model"
    """One line on what the model is (`sff-jax` prints it with the model's name)."""
    second_order: ClassVar[bool] = False
    """True when the state is the Hill state [x, ẋ, y, ẏ, z, ż], its position rows are
    d(position)/dt = velocity exactly, the control adds to the acceleration rows, and
    `acceleration` gives those rows component by component: the solvers' batched kernels
    (`sff_jax._static_programming.hill_kernel`) then differentiate only the three acceleration
    rows."""

    def vector_field(self, t: ScalarLike, x: Array, U: Control, params: DynamicsParams) -> Array:
        """ẋ (model state units per s) at time t (s) under control U (km/s², Hill frame)."""
        return self.field(self.chief(t, params), x, U, params)

    def chief(self, t: ScalarLike, params: DynamicsParams):
        """The time-dependent, state-independent part of the vector field at t (the Keplerian
        chief's radius, rates and anomaly), or None. Solvers evaluate it for all times at once,
        outside their sequential loops."""
        return None

    def field(self, chief, x: Array, U: Control, params: DynamicsParams) -> Array:
        """ẋ given `chief = self.chief(t, params)`: shape (`state_dim`,), the model state's
        units per s."""
        raise NotImplementedError(
            f"model {type(self).__name__} implements no vector field: define field(self, "
            "chief, x, U, params) returning dx/dt of shape (state_dim,) (and chief(t, params), "
            "initial_state, to_hill where needed; docs/user-models.md), or subclass a built-in "
            "model such as sff_jax.Kepler")

    def acceleration(self, chief, X, params: DynamicsParams):
        """For `second_order` models: the free acceleration (a_x, a_y, a_z), km/s², from the
        Hill-state components `X` (six arrays of one shape; broadcasts over trailing batch
        axes), so that `field` = (ẋ, a_x + U_x, ẏ, a_y + U_y, ż, a_z + U_z)."""
        raise NotImplementedError(f"model {self.name!r} is not a second-order Hill model")

    def initial_state(self, X_hill: HillState, params: DynamicsParams) -> Array:
        """Model state at t = 0 for a deputy at Hill state `X_hill`."""
        return X_hill

    def to_hill(self, x: Array, params: DynamicsParams) -> HillState:
        """Hill state of the deputy from the model state."""
        return x

    def with_hill(self, x: Array, X_hill: HillState, params: DynamicsParams) -> Array:
        """The model state `x` (at some time t) with the deputy moved to the Hill state
        `X_hill`, any other part (a chief carried in the state) kept: where a re-plan from an
        estimated state starts (the guidance loop, docs/guidance.md). A model whose state is
        the Hill state needs nothing; one with a state of its own (its own `to_hill`) must
        implement it to be guided."""
        if type(self).to_hill is not Model.to_hill:
            raise NotImplementedError(
                f"model {self.name!r} has a state of its own (it defines to_hill): implement "
                "with_hill(x, X_hill, params) to re-plan on it (docs/user-models.md)")
        return X_hill


class HCW(Model):
    """Model 1, `"hcw"`: the linear Hill–Clohessy–Wiltshire equations about a circular chief of
    radius a (thesis eq. LINEAR_EOM), ω = √(μ/a³); the state is the Hill state. The LQR's design
    model (docs/models.md, model 1: HCW)."""
    name: ClassVar[str] = "hcw"
    state_dim: ClassVar[int] = 6
    description: ClassVar[str] = "linear HCW, circular chief of radius a"
    second_order: ClassVar[bool] = True

    def field(self, chief, x, U, params):
        return hcw(0.0, x, U, params)

    def acceleration(self, chief, X, params):
        return hcw_acceleration_components(chief, X, params)


class Kepler(Model):
    """Model 2, `"kepler"`: nonlinear relative motion about a Keplerian chief of any eccentricity
    (thesis eq. EQN_SFF, corrected), the chief's anomaly from Kepler's equation at every time; the
    state is the Hill state (docs/models.md, model 2: nonlinear Keplerian relative motion)."""
    name: ClassVar[str] = "kepler"
    state_dim: ClassVar[int] = 6
    description: ClassVar[str] = "nonlinear relative motion, Keplerian eccentric chief"
    second_order: ClassVar[bool] = True

    def chief(self, t, params):
        return keplerian_chief(t, params)

    def field(self, chief, x, U, params):
        return kepler_field(chief, x, U, params)

    def acceleration(self, chief, X, params):
        return kepler_acceleration_components(chief, X, params)


class DifferentialJ2(Model):
    """Model 3, `"j2"`: model 2 plus the exact difference of the deputy's and the chief's J2
    accelerations, in the Keplerian Hill frame; the state is the Hill state (docs/models.md, model
    3: differential J2 in the Keplerian Hill frame)."""
    name: ClassVar[str] = "j2"
    state_dim: ClassVar[int] = 6
    description: ClassVar[str] = "nonlinear + exact differential J2, Keplerian Hill frame"

    def chief(self, t, params):
        return keplerian_chief(t, params)

    def field(self, chief, x, U, params):
        return j2_field(chief, x, U, params)


class InertialTruth(Model):
    """Model 4, `"truth"`: chief and deputy in ECI under two-body gravity ± J2, the deputy carried
    relative to the chief; state [r_c, v_c, δr, δv] (12), thrust in the chief's osculating Hill
    frame, output mapped back to it. The plant on which every terminal error is measured
    (docs/models.md, model 4: inertial truth)."""
    name: ClassVar[str] = "truth"
    state_dim: ClassVar[int] = 12
    description: ClassVar[str] = "chief and deputy in ECI, two-body ± J2, osculating Hill output"

    def field(self, chief, x, U, params):
        return truth(0.0, x, U, params)

    def initial_state(self, X_hill, params):
        return truth_initial_state(X_hill, params)

    def to_hill(self, x, params):
        return truth_to_hill(x, params)

    def with_hill(self, x, X_hill, params):
        return truth_with_hill(x, X_hill, params)


MODELS: dict[str, Model] = {m.name: m for m in (HCW(), Kepler(), DifferentialJ2(),
                                                 InertialTruth())}
"""Every model by its CLI name."""


BUILTIN_MODELS = (HCW, Kepler, DifferentialJ2, InertialTruth)


def is_builtin(model: Model) -> bool:
    """True for the package's own models (exactly these classes, not subclasses): the ones the
    batch-last kernels are written and tested for."""
    return type(model) in BUILTIN_MODELS


def default_plant(model: Model) -> Model:
    """The plant a solve re-simulates its controls on: the inertial truth for the built-in
    models; a user model is its own best physics, so it is re-simulated on itself (adaptive
    Dopri8, as the truth)."""
    return MODELS["truth"] if is_builtin(model) else model


def _abstract_dynamics() -> DynamicsParams:
    import jax
    import jax.numpy as jnp

    scalar = jax.ShapeDtypeStruct((), jnp.float64)
    return DynamicsParams(a=scalar, e=scalar, i=scalar, raan=scalar, argp=scalar, nu0=scalar,
                          mu=scalar, j2=scalar, r_e=scalar)


def check_model(model: Model) -> None:
    """Check a user model's interface by shapes alone (`jax.eval_shape`, nothing computed):
    `field` is implemented, and `initial_state` gives (`state_dim`,), `field` (`state_dim`,)
    and `to_hill` (6,). Raises `NotImplementedError` naming the method to write, or
    `ValueError` naming the method, the shape expected and the shape it returned."""
    import jax
    import jax.numpy as jnp

    name = type(model).__name__
    if type(model).field is Model.field:
        raise NotImplementedError(
            f"model {name} does not implement field(self, chief, x, U, params), the vector "
            "field dx/dt every solver and simulator needs (optionally also chief(t, params), "
            "and initial_state / to_hill when its state is not the Hill state; "
            "docs/user-models.md); or subclass a built-in model such as sff_jax.Kepler")
    n = model.state_dim
    f64 = jnp.float64
    dyn = _abstract_dynamics()
    t = jax.ShapeDtypeStruct((), f64)
    hill = jax.ShapeDtypeStruct((6,), f64)
    control = jax.ShapeDtypeStruct((3,), f64)

    def expect(what: str, out, shape: tuple[int, ...], meaning: str) -> None:
        got = getattr(out, "shape", None)
        if got != shape or getattr(out, "dtype", None) is None:
            shown = f"shape {got}" if got is not None else f"{type(out).__name__}"
            raise ValueError(f"model {name}: {what} returned {shown}, need {shape} ({meaning})")

    x0 = jax.eval_shape(model.initial_state, hill, dyn)
    expect("initial_state(X_hill, params)", x0, (n,), f"its state, state_dim = {n}")
    chief = jax.eval_shape(model.chief, t, dyn)
    xdot = jax.eval_shape(model.field, chief, x0, control, dyn)
    expect("field(chief, x, U, params)", xdot, (n,),
           f"dx/dt of its state, state_dim = {n}; set state_dim if the state is not 6 long")
    expect("to_hill(x, params)", jax.eval_shape(model.to_hill, x0, dyn), (6,),
           "the Hill state [x, ẋ, y, ẏ, z, ż]")


def get_model(name: str | Model) -> Model:
    """The model called `name` (one of `MODELS`); a `Model` is returned unchanged, a user
    model after `check_model`."""
    if isinstance(name, Model):
        if not is_builtin(name):
            check_model(name)
        return name
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}: choose one of {', '.join(MODELS)}") from None

