"""Where an environment's instances come from: one fixed EG, a list, or the generator with ranges."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from typing import Any

import numpy as np

from ..families import FAMILIES, MIN_NODES, generate_family
from ..generator import GeneratorConfig, generate
from ..instance import Instance

_GENERATOR_FIELDS = {f.name: f for f in fields(GeneratorConfig)}


#: ``family`` values: ``generator`` (:func:`gnncoord.generator.generate`) or one of the hard-regime
#: families of :mod:`gnncoord.families` (per-agent goals with hubs, neighbourhood support).
SAMPLER_FAMILIES = ("generator", *FAMILIES)


def is_generator_option(name: str) -> bool:
    """Whether ``name`` is a :class:`GeneratorConfig` field or ``family`` (a valid env keyword for multi-EG)."""
    return name in _GENERATOR_FIELDS or name == "family"


class InstanceSampler:
    """Draws the instance of each episode from a fixed instance, a list, or the generator.

    Generator options take a plain value, a ``(low, high)`` tuple (uniform, inclusive for
    integers) or a list (uniform choice), e.g. ``num_nodes=(5, 10), density=["sparse", "dense"]``.
    ``family`` (a name or a list of :data:`SAMPLER_FAMILIES`) picks the graph model per episode; the
    hard-regime families take the drawn ``num_nodes`` (at least 4), ``num_agents``, ``support_cost``
    and, where they have it, ``density`` and ``cost_jitter``; their other options keep their defaults.
    """

    def __init__(self, instance: Instance | None = None, instances: Sequence[Instance] | None = None,
                 generator: GeneratorConfig | None = None, **options: Any):
        if sum(x is not None for x in (instance, instances)) > 1:
            raise ValueError("give either instance or instances, not both")
        if (instance is not None or instances is not None) and (options or generator is not None):
            raise ValueError(f"generator options {sorted(options)} given together with fixed instances")
        unknown = sorted(k for k in options if not is_generator_option(k))
        if unknown:
            raise TypeError(f"unknown generator option(s): {', '.join(unknown)}")
        self.instances: tuple[Instance, ...] | None = None
        if instance is not None:
            self.instances = (instance,)
        elif instances is not None:
            self.instances = tuple(instances)
            if not self.instances:
                raise ValueError("instances: empty list")
        base = generator or GeneratorConfig()
        family = options.pop("family", "generator")
        self.families = list(family) if isinstance(family, (list, tuple)) else [family]
        bad = [f for f in self.families if f not in SAMPLER_FAMILIES]
        if bad or not self.families:
            raise ValueError(f"family must be among {', '.join(SAMPLER_FAMILIES)}, got {family!r}")
        self.fixed = {f: getattr(base, f) for f in _GENERATOR_FIELDS}
        self.ranged: dict[str, Any] = {}
        for key, value in options.items():
            if isinstance(value, (tuple, list)):
                self.ranged[key] = value
            else:
                self.fixed[key] = value
        for key, value in self.ranged.items():
            if isinstance(value, tuple) and len(value) != 2:
                raise ValueError(f"{key}: a range is a (low, high) tuple, got {value!r}")
        if self.instances is None:
            # Fail at construction, not at the first reset: every end of every range must be valid.
            GeneratorConfig(**self.fixed).validate()
            for key, values in self.ranged.items():
                for value in values:
                    GeneratorConfig(**{**self.fixed, key: value}).validate()

    def sample(self, rng: np.random.Generator) -> Instance:
        """The next episode's instance."""
        if self.instances is not None:
            if len(self.instances) == 1:
                return self.instances[0]
            return self.instances[int(rng.integers(len(self.instances)))]
        drawn = dict(self.fixed)
        for key, value in self.ranged.items():
            if isinstance(value, list):
                drawn[key] = value[int(rng.integers(len(value)))]
            elif isinstance(self.fixed[key], int) and not isinstance(self.fixed[key], bool):
                drawn[key] = int(rng.integers(value[0], value[1] + 1))
            else:
                drawn[key] = float(rng.uniform(value[0], value[1]))
        family = self.families[int(rng.integers(len(self.families)))] if len(self.families) > 1 else self.families[0]
        if family == "generator":
            return generate(None, rng, **drawn)

        options = {"support_cost": drawn["support_cost"]}
        if family in ("random", "grid"):
            options["cost_jitter"] = drawn["cost_jitter"]
        if family == "random":
            options["density"] = drawn["density"]
        return generate_family(family, max(MIN_NODES, drawn["num_nodes"]), drawn["num_agents"], rng, **options)

    def _bound(self, key: str) -> Any:
        """The largest value field ``key`` can take."""
        if key in self.ranged:
            return max(self.ranged[key])
        return self.fixed[key]

    @property
    def max_nodes(self) -> int:
        if self.instances is not None:
            return max(i.num_nodes for i in self.instances)
        return int(self._bound("num_nodes"))

    @property
    def max_agents(self) -> int:
        if self.instances is not None:
            return max(i.num_agents for i in self.instances)
        return int(self._bound("num_agents"))

    @property
    def fixed_size(self) -> bool:
        """Every instance has the same ``n`` and ``N`` (needed by fixed-shape spaces)."""
        if self.instances is not None:
            return len({(i.num_nodes, i.num_agents) for i in self.instances}) == 1
        return "num_nodes" not in self.ranged and "num_agents" not in self.ranged

    @property
    def max_cost(self) -> float:
        """An upper bound on every edge and support cost an instance can have (for Box bounds)."""
        if self.instances is not None:
            return max(max(float(i.edge_cost.max()), i.support_cost) for i in self.instances)
        jitter = float(self._bound("cost_jitter"))
        top = max(float(self._bound(k)) for k in ("normal_cost", "risky_cost", "reduced_cost"))
        # The generator rounds jittered costs to 4 decimals, hence the small margin.
        return max(top * (1 + jitter) + 1e-3, float(self._bound("support_cost")))


class MixtureSampler:
    """Draws each episode's instance from one of several generator distributions, chosen by weight.

    ``components`` are ``(weight, options)`` pairs, each ``options`` as :class:`InstanceSampler`'s generator
    options; weights are positive and need not sum to 1. E.g. small graphs mixed into a large-graph stage, so
    a policy trained at scale keeps what it knew on small ones.
    """

    instances = None

    def __init__(self, components: Sequence[tuple[float, dict[str, Any]]], generator: GeneratorConfig | None = None):
        if not components:
            raise ValueError("mixture: at least one component is needed")
        weights = [float(weight) for weight, _ in components]
        if not all(np.isfinite(w) and w > 0 for w in weights):
            raise ValueError(f"mixture: every weight must be a positive number, got {weights}")
        self.samplers = [InstanceSampler(generator=generator, **options) for _, options in components]
        self.weights = np.array(weights) / sum(weights)

    def sample(self, rng: np.random.Generator) -> Instance:
        """The next episode's instance: a component drawn by weight, then its instance."""
        index = int(rng.choice(len(self.samplers), p=self.weights)) if len(self.samplers) > 1 else 0
        return self.samplers[index].sample(rng)

    @property
    def max_nodes(self) -> int:
        return max(s.max_nodes for s in self.samplers)

    @property
    def max_agents(self) -> int:
        return max(s.max_agents for s in self.samplers)

    @property
    def fixed_size(self) -> bool:
        sizes = {(s.fixed.get("num_nodes"), s.fixed.get("num_agents")) for s in self.samplers}
        return all(s.fixed_size for s in self.samplers) and len(sizes) == 1

    @property
    def max_cost(self) -> float:
        return max(s.max_cost for s in self.samplers)


def make_sampler(instance: Instance | None = None, instances: Sequence[Instance] | None = None,
                 generator: GeneratorConfig | None = None, mixture: Sequence | None = None,
                 **options: Any) -> InstanceSampler | MixtureSampler:
    """An env's instance source from its keywords: ``mixture`` (a list of ``(weight, options)``) or the rest."""
    if mixture is None:
        return InstanceSampler(instance, instances, generator, **options)
    if instance is not None or instances is not None or options:
        raise ValueError("mixture: give its components' options inside it, without fixed instances or other "
                         f"generator options (got {sorted(options) or 'fixed instances'})")
    return MixtureSampler(mixture, generator)
