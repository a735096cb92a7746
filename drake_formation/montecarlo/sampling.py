"""What a study runs and how its samples are drawn: the Study (base
scenario, variants, samples), each sample's seed and concrete scenario.

Every sample is drawn from a generator seeded by (``random_seed``, sample
index): any sample can be re-run alone and gives the same numbers."""

import dataclasses
import itertools

import numpy as np

from drake_formation.scenario import (
    Fault,
    Uncertainty,
    draw_uncertainty,
    load_scenario,
    scenario_to_yaml,
    validate,
)

BASELINE = "baseline"


METRICS = (
    "max_position_error",
    "rms_position_error",
    "final_position_error",
    "max_sync_error",
    "rms_sync_error",
    "final_sync_error",
    "settling_time",
    "min_distance",
)


class StudyError(ValueError):
    """A study that cannot be run or resumed as asked (one line)."""


def sample_seed(random_seed: int, index: int) -> int:
    """Returns the generator seed of sample ``index`` (a 32-bit integer)."""
    sequence = np.random.SeedSequence([int(random_seed), int(index)])
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


def sample_scenario(scenario, index: int):
    """Returns (the concrete scenario of sample ``index``, what was drawn):
    :func:`scenario_of_seed` with the sample's seed (:func:`sample_seed`)."""
    return scenario_of_seed(scenario, sample_seed(scenario.random_seed, index))


def scenario_of_seed(scenario, seed: int):
    """Returns (the concrete scenario drawn from ``scenario.uncertainty`` by
    a generator seeded with ``seed``, what was drawn).

    Draws as :func:`drake_formation.scenario.draw_uncertainty` says. The
    controller keeps the nominal mass and inertia (unless the scenario sets
    their estimates). The result has no uncertainty left and takes ``seed``
    as its ``random_seed`` (so ``measurement`` noise differs between
    samples); ScenarioError if a draw is invalid (e.g. a mass of zero).
    """
    from pydrake.common import RandomGenerator

    from drake_formation.model.formation import make_formation

    n = scenario.robots.count
    drawn = draw_uncertainty(scenario.uncertainty, n, RandomGenerator(seed))
    gains = drawn.pop("gains")

    out = dataclasses.replace(
        scenario,
        robots=dataclasses.replace(scenario.robots),
        controller=dataclasses.replace(scenario.controller, **gains),
        planner=dataclasses.replace(scenario.planner),
        uncertainty=Uncertainty(),
        # Each sample's measurement noise is its own realization.
        random_seed=seed,
    )
    if not (
        isinstance(scenario.controller.initial_mass_estimate, list)
        and scenario.controller.initial_mass_estimate
    ):
        out.controller.initial_mass_estimate = (
            scenario.initial_mass_estimates().tolist()
        )
    if not (
        isinstance(scenario.controller.rotational_inertia_estimate, list)
        and scenario.controller.rotational_inertia_estimate
    ):
        out.controller.rotational_inertia_estimate = (
            scenario.rotational_inertia_estimates().tolist()
        )
    out.robots.mass = (scenario.masses() * drawn["mass_scale"]).tolist()
    out.robots.rotational_inertia = (
        scenario.rotational_inertias() * drawn["rotational_inertia_scale"]
    ).tolist()
    q0 = scenario.initial_positions()
    if q0 is None:
        q0 = (
            make_formation(scenario.formation, scenario.robots.count)
            .reference(0.0)
            .q_desired
        )
    offset = np.reshape(drawn["initial_position_offset"], (n, 2))
    out.robots.initial_position = (q0 + offset).tolist()
    out.robots.initial_heading_deg = (
        np.degrees(scenario.initial_headings_rad())
        + drawn["initial_heading_offset_deg"]
    ).tolist()
    # A drawn actuator gain is a fault at t = 0, which a scheduled fault of
    # the robot at t = 0 overrides.
    faulted = {f.robot for f in scenario.planner.faults if f.time <= 0.0}
    if any(g != 1.0 for g in drawn["actuator_gain"]):
        out.planner.faults = [
            Fault(robot=i, time=0.0, actuator_gain=g)
            for i, g in enumerate(drawn["actuator_gain"])
            if i not in faulted
        ] + list(scenario.planner.faults)
    drawn.update(gains)
    validate(out)
    return out, {"seed": seed, **drawn}


@dataclasses.dataclass
class Study:
    """What a study runs: the base scenario (YAML text), the variants and
    their overrides, the number of samples, the build and the settling band
    (m)."""

    scenario: str
    samples: int
    variants: dict = dataclasses.field(default_factory=lambda: {BASELINE: []})
    build: str = "fleet"
    band: float = 1e-3

    def jobs(self, skip=frozenset()):
        """Yields each (variant, index) job not in ``skip``, sample by sample."""
        for index in range(self.samples):
            for variant, overrides in self.variants.items():
                if (variant, index) not in skip:
                    yield {
                        "scenario": self.scenario,
                        "variant": variant,
                        "overrides": list(overrides),
                        "index": index,
                        "build": self.build,
                        "band": self.band,
                    }

    def batches(self, size: int, skip=frozenset()):
        """Yields the pending jobs in lists of up to ``size``, each of one
        variant (a batch shares one scenario), the variants' batches in
        turn (so that what finishes first is paired)."""
        pending = list(self.jobs(skip))
        chunks = []
        for variant in self.variants:
            mine = [job for job in pending if job["variant"] == variant]
            chunks.append([mine[k : k + size] for k in range(0, len(mine), size)])
        for group in itertools.zip_longest(*chunks):
            yield from (chunk for chunk in group if chunk)


def make_study(
    scenario,
    *,
    samples: int,
    compare=(),
    variants=None,
    build: str = "fleet",
    band: float = 1e-3,
) -> Study:
    """Returns a Study of ``scenario`` with a baseline and, if ``compare``
    overrides are given, one variant named after them; ``variants``
    ({name: [overrides]}) adds more, all on the same draws."""
    if samples < 1:
        raise StudyError(f"--samples must be >= 1, got {samples}")
    all_variants = {BASELINE: []}
    if compare:
        all_variants[" ".join(compare)] = list(compare)
    for name, overrides in (variants or {}).items():
        if name in all_variants:
            raise StudyError(f"variant name {name!r} is used twice")
        all_variants[name] = list(overrides)
    for overrides in all_variants.values():
        # Fail now, not in every worker, if an override is malformed.
        load_scenario(data=scenario_to_yaml(scenario), overrides=overrides)
    variants = all_variants
    return Study(
        scenario=scenario_to_yaml(scenario),
        samples=int(samples),
        variants=variants,
        build=build,
        band=float(band),
    )
