"""The closed loop linearized in either mode (:func:`linearize`).

Drake's ``Linearize`` takes a diagram whose state is all continuous or all
discrete of one period (it aborts the process otherwise, Drake's
``DRAKE_DEMAND`` in ``linear_system.cc``). In continuous mode the closed
loop is all continuous, and this is Drake's. In sampled mode the plants'
states are continuous and the controllers' discrete, so the loop is
linearized as what it is: the map from the state at a sample time t_k to the
state at t_k + h, over one control period, differentiated exactly by
simulating it once in AutoDiffXd (RK2 with a step of h, as ``simulate``
integrates by default: exact for a point mass under a held force).
"""

import dataclasses

import numpy as np
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator_
from pydrake.systems.framework import (
    Diagram,
    InputPortSelection,
    OutputPortSelection,
)
from pydrake.systems.primitives import Linearize, LinearSystem


@dataclasses.dataclass(frozen=True)
class Linearization:
    """The closed loop linearized about a Context: ``system`` is Drake's
    LinearSystem without inputs or outputs, x' = A x (continuous;
    ``period`` 0) or x[k+1] = A x[k] (sampled; ``period`` h, s), in the
    deviations from the Context's state; ``eigenvalues`` are A's (1/s, or
    per period); ``state_names`` name x's entries, "<system path>: <name>"
    (e.g. ``robot_0/plant: x``; the fleet's ``plant: x[3]`` for robot 3)."""

    system: LinearSystem
    eigenvalues: np.ndarray
    state_names: tuple
    period: float

    @property
    def A(self) -> np.ndarray:
        return self.system.A()


def linearize(built, context=None) -> Linearization:
    """Linearizes the closed loop of ``built`` (build_diagram's
    ClosedLoopDiagram) about ``context`` (default: its default Context, the
    scenario's start), in the scenario's mode: continuous, Drake's
    ``Linearize`` (x' = A x); sampled, the map over one control period from
    the state before the updates at the Context's time t_k to the state
    before those at t_k + h (x[k+1] = A x[k]). At a static formation with
    the robots at rest at their goals this is an equilibrium; elsewhere A
    is the Jacobian of that map (the formation's motion and the affine term
    left out). Raises ValueError (one line) where it cannot linearize: a
    system without AutoDiffXd (the safety filter), or abstract state."""
    diagram = built.diagram
    context = diagram.CreateDefaultContext() if context is None else context
    if built.safety is not None:
        raise ValueError(
            "linearize: the safety filter (safety.min_distance > 0) computes on "
            "floats only (a QP per sample); linearize the loop without it"
        )
    if context.num_abstract_states():
        raise ValueError("linearize: the diagram holds abstract state")
    names = _state_names(diagram)
    if built.mode == "continuous":
        if context.num_discrete_state_groups():
            raise ValueError(
                "linearize: continuous mode, but the diagram holds discrete "
                f"state ({_first_discrete(diagram)})"
            )
        try:
            system = Linearize(
                diagram,
                context,
                input_port_index=InputPortSelection.kNoInput,
                output_port_index=OutputPortSelection.kNoOutput,
            )
        except RuntimeError as error:
            raise ValueError(f"linearize: {_first_line(error)}") from None
        period = 0.0
    else:
        A = _period_map_jacobian(diagram, context, built.period)
        n = len(A)
        system = LinearSystem(
            A, np.zeros((n, 0)), np.zeros((0, n)), np.zeros((0, 0)), built.period
        )
        period = built.period
    A = system.A()
    if len(names) != len(A):  # a leaf of unknown layout would misname them
        raise AssertionError(f"{len(names)} state names for {len(A)} states")
    return Linearization(system, np.linalg.eigvals(A), tuple(names), period)


def _period_map_jacobian(diagram, context, period: float) -> np.ndarray:
    """d x(t + h) / d x(t): the continuous state, then every discrete
    group, simulated over one period in AutoDiffXd."""
    try:
        ad = diagram.ToAutoDiffXd()
    except RuntimeError as error:
        raise ValueError(f"linearize: {_first_line(error)}") from None
    ad_context = ad.CreateDefaultContext()
    ad_context.SetTimeStateAndParametersFrom(context)
    x = InitializeAutoDiff(_state(context)).ravel()
    start = context.num_continuous_states()
    ad_context.SetContinuousState(x[:start])
    for k in range(context.num_discrete_state_groups()):
        size = context.get_discrete_state(k).size()
        ad_context.SetDiscreteState(k, x[start : start + size])
        start += size
    simulator = Simulator_[AutoDiffXd](ad, ad_context)
    ResetIntegratorFromFlags(simulator, "runge_kutta2", AutoDiffXd(period))
    simulator.Initialize()
    t0 = context.get_time()
    # The updates at t0 + h are the next period's.
    simulator.AdvanceTo(t0 + period)
    return ExtractGradient(_state(simulator.get_context()))


def _state(context) -> np.ndarray:
    """The continuous state, then every discrete group, as one vector."""
    return np.concatenate(
        [
            context.get_continuous_state_vector().CopyToVector(),
            *(
                context.get_discrete_state(k).CopyToVector()
                for k in range(context.num_discrete_state_groups())
            ),
        ]
    )


def _leaves(system, path=()):
    """Yields (path, leaf system) of a Diagram's leaves in state order."""
    if isinstance(system, Diagram):
        for child in system.GetSystems():
            yield from _leaves(child, (*path, child.get_name()))
    else:
        yield path, system


def _state_names(diagram) -> list:
    """The names of the continuous states, then of the discrete groups'
    entries, in the order of the diagram's state vectors."""
    continuous, discrete = [], []
    for path, leaf in _leaves(diagram):
        where = "/".join(path)
        context = leaf.CreateDefaultContext()
        names = getattr(leaf, "state_names", None)
        own = names() if names is not None else {}
        size = context.num_continuous_states()
        continuous += [
            f"{where}: {name}" for name in own.get("continuous", _indexed("xc", size))
        ]
        for k in range(context.num_discrete_state_groups()):
            size = context.get_discrete_state(k).size()
            labels = own.get("discrete", [])
            label = labels[k] if k < len(labels) else f"xd{k}"
            discrete += [f"{where}: {name}" for name in _indexed(label, size)]
    return continuous + discrete


def _indexed(label: str, size: int) -> list:
    return [label] if size == 1 else [f"{label}[{j}]" for j in range(size)]


def _first_discrete(diagram) -> str:
    for path, leaf in _leaves(diagram):
        if leaf.CreateDefaultContext().num_discrete_state_groups():
            return "/".join(path)
    return ""


def _first_line(error) -> str:
    return " ".join(str(error).split())[:300]
