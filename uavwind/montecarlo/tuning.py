"""Fitting a strategy's gains by Monte Carlo rollouts on training seeds, scored on held-out ones.

The objective is the strategy's own measure averaged over the training flights (the
config's ``[sweep] headings_deg`` x seed indices 0 .. train_seeds - 1 of ``[wind] seed``),
relative to the reference's over the same flights: the energy-corrected power for a powered
aircraft, minus the energy-height rate for an unpowered one (``flight.Summary``), both to
be lowered; with ``over_axes`` the mean of that ratio over the values of the config's
``[sweep]`` axis (each value a grid point of the training, weighted alike).  The gains are numeric options of
the strategy (``Strategy.OPTIONS``, linear in their normalized values), so the training
flights are one compiled, vmapped program whose options are its arguments.

Two methods (``method``):

* ``"nelder-mead"`` (default): scipy's Nelder-Mead on the objective, derivative-free;
* ``"gradient"``: scipy's L-BFGS-B with the objective's gradient by forward-mode autodiff
  through the rollouts (``jax.jacfwd``: a handful of gains, so forward mode costs a few
  flights and no memory for the tape of a 6,000-step scan).

Why Nelder-Mead by default: the closed loop is piecewise smooth (rate limits, bounds,
clipped commands), and in turbulence its mean over a few dozen flights is rough on the
scale of the gains' steps.  Measured (moderate turbulence, the gust-soaring aircraft, 12
headings x 4 seeds, 120 s, zero gains): the autodiff gradient of lift_gain -4.8e-4 against
central differences of -5.3e-4 / -7.9e-4 / -1.2e-3 at steps 0.1 / 0.01 / 0.001; the
gradient is exact for the sampled flights, but the objective's local slope is not its
trend, so a gradient method stalls where a simplex does not (``benchmarks/README.md``).

A fit is scored on held-out seeds: seed indices 0 .. test_seeds - 1 of another base seed
(``test_seed``, by default the training one + 1), each seed's heading-mean benefit against
the reference flown through the same wind, with a 95 % Student-t interval over seeds (as
``results.metrics``).  The tuned config (``tuned_config``) records the training seeds
(``fitted_seed``, ``fitted_seeds``), and a config that flies those gains on them is refused.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np
from scipy import optimize, stats

from uavwind import guidance
from uavwind.config.files import Overrides
from uavwind.config.schema import axis_values
from uavwind.config.validation import Config, component_table
from uavwind.errors import ConfigError
from uavwind.montecarlo.grid import heading_values
from uavwind.numerics import ordered_sum
from uavwind.simulation import flight
from uavwind.simulation.problem import Problem, normalize
from uavwind.wind.base import wind_key

METHODS = ("nelder-mead", "gradient")


@dataclass(frozen=True)
class Score:
    """Benefit of the tuned strategy over the reference on one set of seeds.

    Attributes:
        base_seed, seeds: the flights' ``[wind] seed`` and seed indices 0 .. seeds - 1.
        headings: headings per seed.
        mean, ci_low, ci_high: mean per-seed benefit and its 95 % interval (percent of the
            reference's energy-corrected power, or the energy-height rate gained [ft/s] for
            an unpowered aircraft).
        units: ``"%"`` or ``"ft/s"``.
        strategy_measure, reference_measure: the heading-and-seed means of the measure
            (the energy-corrected power [hp] or energy-height rate [ft/s]).
        excluded: flights without a finite measure (dropped with their reference).
    """

    base_seed: int
    seeds: int
    headings: int
    mean: float
    ci_low: float
    ci_high: float
    units: str
    strategy_measure: float
    reference_measure: float
    excluded: int

    def text(self) -> str:
        return (f"{self.mean:+.2f} {self.units} [{self.ci_low:+.2f}, {self.ci_high:+.2f}] on seeds 0..{self.seeds - 1} "
                f"of base seed {self.base_seed} ({self.headings} headings each)")


@dataclass(frozen=True)
class TuneResult:
    """What ``tune`` found.

    Attributes:
        strategy: the tuned strategy's name.
        gains: ``{key: value}`` in the config's units (its ``[guidance.NAME]`` keys).
        start: the starting gains, likewise.
        method: ``"nelder-mead"`` or ``"gradient"``.
        evaluations: objective evaluations (a gradient counts as one).
        train, test: ``Score`` on the training and the held-out seeds.
        objective_start, objective: the training objective at the start and at the result
            (normalized; lower is better).
        seconds: wall time of the fit.
        history: ``[(evaluation, objective)]`` of each improvement.
    """

    strategy: str
    gains: dict
    start: dict
    method: str
    evaluations: int
    train: Score
    test: Score
    objective_start: float
    objective: float
    seconds: float
    history: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"strategy": self.strategy, "gains": self.gains, "start": self.start, "method": self.method,
                "evaluations": self.evaluations, "train": vars(self.train), "test": vars(self.test),
                "objective_start": self.objective_start, "objective": self.objective, "seconds": self.seconds,
                "history": self.history}

    def summary(self) -> str:
        gains = ", ".join(f"{k} = {v:.6g}" for k, v in self.gains.items())
        return (f"{self.strategy}: {gains}\n"
                f"  fitted by {self.method} in {self.evaluations} evaluations ({self.seconds:.0f} s); training objective "
                f"{self.objective_start:.6g} -> {self.objective:.6g}\n"
                f"  training: {self.train.text()}\n"
                f"  held out: {self.test.text()}")


def gain_keys(strategy, requested=None) -> list[str]:
    """The gains to fit: ``requested`` (checked), else every numeric option named ``*_gain``."""
    options = list(strategy.OPTIONS)
    if requested is None:
        chosen = [k for k in options if k.endswith("_gain")]
        if not chosen:
            raise ConfigError(f"[guidance] strategy = {strategy.name!r} has no gains to tune (numeric options named "
                              f"*_gain); tunable strategies: those with such options, e.g. 'gust_soaring'")
        return chosen
    unknown = [k for k in requested if k not in options]
    if unknown or not requested:
        raise ConfigError(f"--gains {','.join(requested)!s}: {'unknown ' + ', '.join(unknown) if unknown else 'none given'}; "
                          f"allowed: numeric options of {strategy.name!r}: {', '.join(options) or 'none'}")
    return list(requested)


def _unit_leaves(strategy, table, scales, key) -> Any:
    """The normalized options' change per unit of ``key``; refused unless they are linear in it."""
    at = lambda v: [np.asarray(x, float) for x in jax.tree_util.tree_leaves(strategy.normalize({**table, key: v}, scales))]
    one, two, three = at(1.0), at(2.0), at(3.0)
    if not all(np.allclose(c - a, 2.0 * (b - a), rtol=1e-12, atol=1e-15) for a, b, c in zip(one, two, three)):
        raise ConfigError(f"--gains {key}: the options of {strategy.name!r} are not linear in it, so it cannot be fitted "
                          "here (a gain scales its term of the law; choose *_gain options)")
    structure = jax.tree_util.tree_structure(strategy.normalize({**table, key: 1.0}, scales))
    return jax.tree_util.tree_unflatten(structure, [b - a for a, b in zip(one, two)])


def _flights(prob: Problem, name: str, headings, base_seed: int, seeds: int) -> tuple[Callable, Callable]:
    """``(options, model) -> measure of each flight (seeds, headings)`` of the strategy and
    ``model -> the reference's`` (jitted; ``model`` one grid point's ``prob.model``)."""
    unpowered = prob.components.unpowered
    reference = prob.components._replace(strategy=prob.strategies.get("reference") or guidance.get("reference"))
    tuned = prob.components._replace(strategy=prob.strategies[name])
    keys = jax.vmap(lambda i: wind_key(base_seed, i))(jnp.arange(seeds))
    psi = jnp.asarray(np.radians(headings), prob.dtype)

    def measure(summary):
        return -summary.energy_rate if unpowered else summary.energy_corrected_power

    def grid(model, components):
        def one(key, heading):
            m = model._replace(initial=model.initial._replace(heading=heading))
            return measure(flight.run(m, key, components, prob.schedule))

        return jax.vmap(lambda k: jax.vmap(lambda h: one(k, h))(psi))(keys)

    def with_options(model, options):
        return model._replace(strategies={**model.strategies, name: options})

    return (jax.jit(lambda options, model: grid(with_options(model, options), tuned)),
            jax.jit(lambda model: grid(model, reference)))


def _mean_flights(values):
    """The mean over each grid point's flights (the last two axes) in a fixed order: the
    strategy's and the reference's means come from different programs, and a reduction's
    association (so its last bits) could differ between them (``numerics``)."""
    flat = values.reshape(values.shape[:-2] + (-1,))
    return ordered_sum([flat[..., j] for j in range(flat.shape[-1])]) / flat.shape[-1]


def _grid_models(cfg: Config, prob: Problem, over_axes: bool) -> list:
    """The models of the training grid points: the config's, or (``over_axes``) one per value
    of its ``[sweep] axes`` (at most one axis; each value must keep the compiled flight)."""
    axes = cfg["sweep"]["axes"]
    if not over_axes or not axes:
        return [prob.model]
    if len(axes) > 1:
        raise ConfigError(f"--over-axes: the config has {len(axes)} [sweep] axes ({', '.join(axes)}); at most one")
    (key, spec), = axes.items()
    models = []
    for v in axis_values(spec):
        p = normalize(cfg.replace(Overrides({key: v}, {key: f"[sweep] axes {key} value {v!r}"})))
        if (p.schedule, p.components, p.strategies) != (prob.schedule, prob.components, prob.strategies):
            raise ConfigError(f"--over-axes: [sweep] axis {key} = {v!r} changes the compiled flight (a component, a "
                              "static option or the time grid); train on one value instead")
        models.append(p.model)
    return models


def _score(strategy_values, reference_values, base_seed, scales, unpowered) -> Score:
    s, r = np.asarray(strategy_values, float), np.asarray(reference_values, float)
    valid = np.isfinite(s) & np.isfinite(r)
    sm = np.where(valid, s, np.nan)
    rm = np.where(valid, r, np.nan)
    s_avg, r_avg = np.nanmean(sm, axis=1), np.nanmean(rm, axis=1)
    if unpowered:  # the energy-height rate gained, ft/s (the measure is minus the normalized rate)
        per_seed, units = (r_avg - s_avg) * scales.speed_fts, "ft/s"
        to = lambda x: -x * scales.speed_fts
    else:
        per_seed, units = 100.0 * (r_avg - s_avg) / r_avg, "%"
        to = scales.to_hp
    per_seed = per_seed[np.isfinite(per_seed)]
    n = per_seed.size
    mean = float(np.mean(per_seed)) if n else math.nan
    half = float(stats.t.ppf(0.975, n - 1) * np.std(per_seed, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return Score(base_seed, s.shape[0], s.shape[1], mean, mean - half, mean + half, units,
                 float(to(np.nanmean(sm))), float(to(np.nanmean(rm))), int((~valid).sum()))


def tune(cfg: Config, *, gains=None, train_seeds: int = 4, test_seeds: int = 8, test_seed: int | None = None,
         method: str = "nelder-mead", evaluations: int = 120, step: float = 0.5, over_axes: bool = False,
         progress: Callable[[int, float], None] | None = None) -> TuneResult:
    """Fit the gains of the config's ``[guidance] strategy`` (module docstring).

    Args:
        cfg: a validated config; its strategy, headings, flight and wind are the training ones.
        gains: the option keys to fit (default: every numeric option named ``*_gain``).
        train_seeds: seed indices 0 .. train_seeds - 1 of ``[wind] seed`` to fit on.
        test_seeds: seed indices of the held-out base seed to score on.
        test_seed: the held-out base seed (default ``[wind] seed + 1``); not the training one.
        method: ``"nelder-mead"`` or ``"gradient"``.
        evaluations: the most objective evaluations of the fit.
        step: Nelder-Mead's initial simplex step in each gain [its config units].
        over_axes: train (and score) on every value of the config's one ``[sweep]`` axis
            (e.g. the paper's 25 frequencies), not only on its configured value.
        progress: called as ``progress(evaluation, best objective)``.

    Returns:
        ``TuneResult``.
    """
    name = cfg["guidance"]["strategy"]
    base_seed = int(cfg["wind"]["seed"])
    test_seed = base_seed + 1 if test_seed is None else int(test_seed)
    for what, value, lo in (("train_seeds", train_seeds, 1), ("test_seeds", test_seeds, 2), ("evaluations", evaluations, 1)):
        if not isinstance(value, int) or isinstance(value, bool) or value < lo:
            raise ConfigError(f"{what} = {value!r}: must be an integer >= {lo}")
    if method not in METHODS:
        raise ConfigError(f"method = {method!r}: must be one of {', '.join(METHODS)}")
    if test_seed == base_seed:
        raise ConfigError(f"test_seed = {test_seed}: must differ from [wind] seed = {base_seed}, the training seeds' "
                          "base seed (a held-out score needs other flights)")
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise ConfigError(f"step = {step!r}: must be a number > 0")
    prob = normalize(cfg)
    strategy = prob.strategies[name]
    keys = gain_keys(strategy, gains)
    table = component_table(cfg.data, "guidance", strategy)
    start = {k: float(table[k]) for k in keys}
    units = {k: _unit_leaves(strategy, table, prob.scales, k) for k in keys}
    zero = strategy.normalize({**table, **{k: 0.0 for k in keys}}, prob.scales)
    headings = heading_values(cfg["sweep"]["headings_deg"])

    def options_of(x):
        leaves = jax.tree_util.tree_map(lambda z: jnp.asarray(z, prob.dtype), zero)
        for i, k in enumerate(keys):
            leaves = jax.tree_util.tree_map(lambda a, u: a + x[i] * jnp.asarray(u, prob.dtype), leaves, units[k])
        return leaves

    # The grid points stacked on a leading axis: one vmapped program flies them all (a Python
    # loop over them would run batches 25 times smaller).
    models = jax.tree_util.tree_map(lambda *leaves: jnp.stack([jnp.asarray(x) for x in leaves]),
                                    *_grid_models(cfg, prob, over_axes))
    train_one, train_ref_one = _flights(prob, name, headings, base_seed, train_seeds)
    train = jax.jit(jax.vmap(train_one, in_axes=(None, 0)))
    train_ref = jax.jit(jax.vmap(train_ref_one))
    references = _mean_flights(train_ref(models))
    # The mean over grid points of each one's measure relative to the reference's (1 at the
    # reference; every point counts alike).  Non-finite flights make it +inf (Nelder-Mead
    # rejects the point).
    objective_of = jax.jit(lambda x: jnp.mean(_mean_flights(train(options_of(x), models)) / references))
    count, best, history = [0], [math.inf], []
    t0 = time.perf_counter()

    def record(value):
        count[0] += 1
        if value < best[0]:
            best[0] = value
            history.append((count[0], value))
        if progress is not None:
            progress(count[0], best[0])

    def f(x):
        value = float(objective_of(jnp.asarray(x)))
        value = value if math.isfinite(value) else math.inf
        record(value)
        return value

    x0 = np.asarray([start[k] for k in keys])
    objective_start = f(x0)
    if method == "nelder-mead":
        simplex = np.vstack([x0] + [x0 + step * np.eye(len(keys))[i] for i in range(len(keys))])
        res = optimize.minimize(f, x0, method="Nelder-Mead",
                                options={"maxfev": evaluations - 1, "initial_simplex": simplex, "xatol": 1e-3,
                                         "fatol": 1e-9 * abs(objective_start)})
    else:
        value_and_grad = jax.jit(jax.jacfwd(lambda x: (objective_of(x), objective_of(x)), has_aux=True))

        def fg(x):
            g, v = value_and_grad(jnp.asarray(x))
            v = float(v)
            record(v if math.isfinite(v) else math.inf)
            g = np.asarray(g, float)
            return (v, g) if math.isfinite(v) and np.all(np.isfinite(g)) else (math.inf, np.zeros_like(g))

        res = optimize.minimize(fg, x0, jac=True, method="L-BFGS-B", options={"maxfun": evaluations - 1})
    x = np.asarray(res.x, float)
    # The best point evaluated (scipy's answer is it, but a rejected last step must not win).
    objective = float(objective_of(jnp.asarray(x)))
    if not objective <= objective_start:
        x, objective = x0, objective_start
    seconds = time.perf_counter() - t0
    tuned = {k: float(x[i]) for i, k in enumerate(keys)}
    options = options_of(jnp.asarray(x))
    # Scores pool the grid points' flights per seed (each point's headings side by side).
    pooled = lambda values: np.concatenate(list(np.asarray(values)), axis=1)
    train_score = _score(pooled(train(options, models)), pooled(train_ref(models)), base_seed, prob.scales,
                         prob.components.unpowered)
    test_one, test_ref_one = _flights(prob, name, headings, test_seed, test_seeds)
    test, test_ref = jax.vmap(test_one, in_axes=(None, 0)), jax.vmap(test_ref_one)
    test_score = _score(pooled(test(options, models)), pooled(test_ref(models)), test_seed, prob.scales,
                        prob.components.unpowered)
    return TuneResult(name, tuned, start, method, count[0], train_score, test_score, objective_start, objective, seconds,
                      history)


def tuned_config(result: TuneResult, extends: str, overrides: Mapping[str, Any] = ()) -> dict:
    """The config that flies the tuned gains on the held-out seeds: ``extends`` the tuning's
    config, its overrides, ``[guidance.NAME]`` with the gains and the seeds they were fitted
    on, and ``[wind] seed`` the held-out base seed (nested tables, ready for a TOML writer)."""
    out: dict = {"extends": extends}

    def put(dotted: str, value):
        *path, key = dotted.split(".")
        table = out
        for part in path:
            table = table.setdefault(part, {})
        table[key] = value

    for dotted, value in dict(overrides).items():
        put(dotted, value)
    put("wind.seed", result.test.base_seed)
    put("guidance.strategy", result.strategy)
    for key, value in {**result.gains, "fitted_seed": result.train.base_seed, "fitted_seeds": result.train.seeds}.items():
        put(f"guidance.{result.strategy}.{key}", value)
    return out
