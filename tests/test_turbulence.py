"""Spectral turbulence (wind/turbulence.py) and sums of fields (wind/composite.py).

Expected values are the standard's (MIL-F-8785C Figure 7 and its low-altitude model, typed here from the
standard's table as JSBSim's FGWinds lists it) and the closed forms of the von Karman and
Dryden spectra and correlations, computed here by quadrature; statistics are estimated from
samples of the field over stated numbers of seeds and points, and their tolerances are
derived from those numbers in the comments, not fitted to the outcome.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import CONFIGS

from uavwind import api, config, wind
from uavwind.cli import main
from uavwind.errors import ConfigError
from uavwind.model.normalization import Scales
from uavwind.simulation import problem
from uavwind.simulation.problem import wind_key
from uavwind.montecarlo import grid
from uavwind.wind import turbulence as T

SCANEAGLE = CONFIGS / "scaneagle.toml"


def _problem(overrides=None, model="turbulence"):
    return problem.normalize(config.load(SCANEAGLE, {"wind.model": model, **(overrides or {})}))


def _points(seed, n, extent):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.uniform(-extent, extent, (n, 3))), jnp.asarray(rng.uniform(0.0, 50.0, n))


@jax.jit
def _velocity_at(params, positions):
    return jax.vmap(lambda r: T.sample(params, r, 0.0).velocity)(positions)


# ------------------------------------------------------------------ the field's structure
# (Its closed-form gradient and rate against autodiff, for these settings and in sums, are
# tests/test_components.py's.)

@jax.jit
def _gradients(spec, key, positions, times):
    """The closed-form gradient of the realization of ``spec`` from ``key`` at every point."""
    return jax.vmap(T.sample, in_axes=(None, 0, 0))(T.realize(spec, key), positions, times).gradient


@pytest.mark.parametrize("overrides", [
    {},
    {"wind.turbulence.spectrum": "dryden", "wind.turbulence.frozen": True},
    {"wind.turbulence.altitude_ft": 300.0, "wind.turbulence.modes": 64},
], ids=["von_karman", "dryden-frozen", "low-altitude"])
def test_the_field_is_divergence_free(overrides):
    """Every mode's amplitude is perpendicular to its wave vector, so the trace of the
    gradient vanishes: to 1e-13 of the largest entry at every point (tests/test_components.py
    checks this gradient against jacfwd to 1e-12 of the same entry)."""
    pos, t = _points(11, 16, 30.0)
    gradient = np.asarray(_gradients(_problem(overrides).model.wind, wind_key(3, 1), pos, t))
    for g in gradient:
        assert abs(float(np.trace(g))) <= 1e-13 * float(np.max(np.abs(g)))
    assert float(np.max(np.abs(gradient))) > 0.0


def test_the_field_is_its_modes_written_out_and_carried_with_the_mean_wind():
    """Against the field written here with jnp.cos (not the package's sine): its wind and,
    by jacfwd, its gradient; and Taylor's hypothesis in both directions: W(r + U t, t) =
    W(r, 0) when carried, W(r, t) = W(r, 0) when frozen."""
    prob = _problem({"wind.turbulence.modes": 64})
    p = T.realize(prob.model.wind, wind_key(2, 3))

    def written_out(r, t):
        phase = (p.wavevector * (r - p.advection * t)).sum(axis=1) + p.phase
        return p.mean_velocity + (p.amplitude * jnp.cos(phase)[:, None]).sum(axis=0)

    pos, t = _points(4, 8, 30.0)
    sample = jax.jit(jax.vmap(lambda r, s: T.sample(p, r, s)))(pos, t)
    np.testing.assert_allclose(sample.velocity, jax.vmap(written_out)(pos, t), rtol=0, atol=1e-13)
    np.testing.assert_allclose(sample.gradient, jax.jit(jax.vmap(jax.jacfwd(written_out)))(pos, t), rtol=0, atol=1e-12)
    carried = jax.jit(jax.vmap(lambda r, s: T.sample(p, r + p.mean_velocity * s, s).velocity))(pos, t)
    np.testing.assert_allclose(carried, jax.jit(jax.vmap(lambda r: T.sample(p, r, 0.0).velocity))(pos), rtol=0, atol=1e-12)
    assert float(jnp.linalg.norm(p.advection)) == pytest.approx(20.0 / 134.5)
    frozen = T.realize(_problem({"wind.turbulence.modes": 64, "wind.turbulence.frozen": True}).model.wind, wind_key(2, 3))
    np.testing.assert_array_equal(T.sample(frozen, pos[0], 40.0).velocity, T.sample(frozen, pos[0], 0.0).velocity)


def test_a_sum_is_the_sum_of_its_terms_each_the_same_realization_as_alone():
    prob = _problem({"wind.turbulence.modes": 32}, ["boundary_layer", "turbulence", "gust"])
    key, where = wind_key(0, 5), jnp.array([0.3, -1.0, 0.2])
    at = jax.jit(lambda m, spec: m.sample(m.realize(spec, key), where, 2.0), static_argnums=0)
    summed = at(prob.wind_model, prob.model.wind)
    parts = []
    for name, spec in zip(["boundary_layer", "turbulence", "gust"], prob.model.wind):
        alone = _problem({"wind.turbulence.modes": 32}, name)
        for a, b in zip(jax.tree_util.tree_leaves(alone.model.wind), jax.tree_util.tree_leaves(spec), strict=True):
            np.testing.assert_array_equal(a, b)
        parts.append(at(wind.get(name), spec))
    for field in ("velocity", "gradient", "rate"):
        expected = getattr(parts[0], field) + getattr(parts[1], field) + getattr(parts[2], field)
        np.testing.assert_array_equal(getattr(summed, field), expected)
    assert prob.wind_model is _problem({"wind.turbulence.modes": 32}, ["boundary_layer", "turbulence", "gust"]).wind_model


# ------------------------------------------------------------------ the standard's tables

# MIL-F-8785C Figure 7 at every altitude it lists [ft]: sigma [ft/s] for 1e-2, 1e-3, 1e-5.
FIGURE_7 = {500.0: (6.6, 8.6, 15.6), 1750.0: (6.9, 9.6, 17.6), 3750.0: (7.4, 10.6, 23.0), 7500.0: (6.7, 10.1, 23.6),
            15000.0: (4.6, 8.0, 22.1), 25000.0: (2.7, 6.6, 20.0), 35000.0: (0.4, 5.0, 16.0), 45000.0: (0.0, 4.2, 15.1),
            55000.0: (0.0, 2.7, 12.1), 65000.0: (0.0, 0.0, 7.9), 75000.0: (0.0, 0.0, 6.2), 80000.0: (0.0, 0.0, 5.1)}


@pytest.mark.parametrize("altitude", [a for a in FIGURE_7 if a > 2000.0])
def test_high_altitude_intensities_are_the_standards_table(altitude):
    for intensity, expected in zip(("light", "moderate", "severe"), FIGURE_7[altitude]):
        for spectrum, length in (("von_karman", 2500.0), ("dryden", 1750.0)):
            assert T.standard_turbulence(altitude, intensity, spectrum, Scales) == pytest.approx((expected, length), abs=1e-12)


def test_low_altitude_and_blend_follow_the_standard():
    # Below 1,000 ft: sigma_w = 0.1 W20 (W20 = 15 / 30 / 45 kt = 25.317 / 50.634 / 75.951 ft/s), L_w = h.
    for intensity, knots in (("light", 15), ("moderate", 30), ("severe", 45)):
        sigma, length = T.standard_turbulence(400.0, intensity, "von_karman", Scales)
        assert sigma == pytest.approx(0.1 * knots * 1852.0 / 0.3048 / 3600.0, rel=1e-9) and length == 400.0
    # 1,500 ft: halfway between 1,000 ft (low model) and 2,000 ft (Figure 7 between 1,750 and 3,750 ft).
    sigma_2000 = 9.6 + (10.6 - 9.6) * (2000.0 - 1750.0) / (3750.0 - 1750.0)
    sigma, length = T.standard_turbulence(1500.0, "moderate", "dryden", Scales)
    assert sigma == pytest.approx(0.5 * (0.1 * 30 * 1852.0 / 0.3048 / 3600.0) + 0.5 * sigma_2000, rel=1e-9)
    assert length == pytest.approx(0.5 * 1000.0 + 0.5 * 1750.0)


def test_spectra_integrate_to_the_variance_and_have_the_standards_one_dimensional_forms():
    """integral E = 3 sigma^2 / 2, and E11(k1) = int_k1^inf E(k)/k (1 - k1^2/k^2) dk is the
    standard's 1-D form, for both spectra (quadrature on a log grid)."""
    k = np.geomspace(1e-6, 1e10, 600_001)  # the von Karman tail beyond 1e10 holds under 1e-6 of the variance
    for dryden in (0.0, 1.0):
        e = T.energy_spectrum(k, 1.3, 2.0, dryden)
        assert np.trapezoid(e * k, np.log(k)) == pytest.approx(1.5 * 1.3**2, rel=1e-5)
        for k1 in (0.05, 0.5, 3.0):
            q = np.geomspace(k1, 1e10, 400_001)  # from k1 exactly: the lateral integrand is not 0 there
            eq = T.energy_spectrum(q, 1.3, 2.0, dryden)
            e11 = np.trapezoid(eq * (1 - k1**2 / q**2), np.log(q))
            assert e11 == pytest.approx(T.longitudinal_spectrum(k1, 1.3, 2.0, dryden), rel=1e-6)
            e22 = 0.5 * np.trapezoid(eq * (1 + k1**2 / q**2), np.log(q))
            assert e22 == pytest.approx(T.lateral_spectrum(k1, 1.3, 2.0, dryden), rel=1e-6)


# ------------------------------------------------------------------ statistics from samples


def _correlation_reference(dryden: bool) -> float:
    """Longitudinal correlation f(L) at lag L: exp(-1) (Dryden); for von Karman
    2^(2/3) / Gamma(1/3) xi^(1/3) K_(1/3)(xi), xi = 1/a, with K by its integral
    K_nu(x) = int_0^inf exp(-x cosh t) cosh(nu t) dt."""
    if dryden:
        return math.exp(-1.0)
    xi = 1.0 / T.VON_KARMAN_A
    t = np.linspace(0.0, 12.0, 200_001)
    k_third = np.trapezoid(np.exp(-xi * np.cosh(t)) * np.cosh(t / 3.0), t)
    return 2.0 ** (2.0 / 3.0) / math.gamma(1.0 / 3.0) * xi ** (1.0 / 3.0) * k_third


@pytest.mark.parametrize("spectrum", ["von_karman", "dryden"])
def test_standard_deviation_and_correlation_at_lag_l(spectrum):
    """15,000 ft, moderate (sigma 8 ft/s, L 2,500 ft), 256 modes over wavelengths from 10 ft:
    the band resolves 99.1 % (von Karman) and 99.8 % (Dryden) of the variance, so sigma is
    0.5 % low by design.  100 seeds x 400 points at random: each seed's estimate of sigma_i^2
    scatters by about 20 % (some 50 energetic modes), so the mean over 100 seeds is good to
    about 2 %, 1 % in sigma; the 3 % bound is 3 standard errors.  The correlation at lag L
    (pairs separated by L in a random direction, longitudinal components) scatters by about
    0.1 per seed: 0.01 over 100 seeds, tolerance 0.04.  With the default band (from 80 ft)
    the field's sigma is the standard's times the square root of the resolved fraction
    (``resolved_fraction``, 0.96 von Karman), checked on the same draws."""
    prob = _problem({"wind.turbulence.spectrum": spectrum, "wind.turbulence.min_wavelength_ft": 10.0})
    default = _problem({"wind.turbulence.spectrum": spectrum}).model.wind
    spec = prob.model.wind
    sigma, length = float(spec.sigma), float(spec.length_scale)
    assert sigma * prob.scales.speed_fts == pytest.approx(8.0)
    rng = np.random.default_rng(2)
    squares, products, lag_squares, default_squares = np.zeros(3), 0.0, 0.0, np.zeros(3)
    seeds, pairs = 100, 400
    for s in range(seeds):
        params = T.realize(spec, wind_key(7, s))
        a = rng.uniform(-20 * length, 20 * length, (pairs, 3))
        e = rng.normal(size=(pairs, 3))
        e /= np.linalg.norm(e, axis=1, keepdims=True)
        u = np.asarray(_velocity_at(params, jnp.asarray(np.concatenate([a, a + length * e])))) - np.asarray(spec.mean_velocity)
        squares += (u[:pairs] ** 2).mean(axis=0)
        d = np.asarray(_velocity_at(T.realize(default, wind_key(7, s)), jnp.asarray(a))) - np.asarray(default.mean_velocity)
        default_squares += (d**2).mean(axis=0)
        products += np.mean(np.sum(u[:pairs] * e, axis=1) * np.sum(u[pairs:] * e, axis=1))
        lag_squares += np.mean(np.sum(u[:pairs] * e, axis=1) ** 2)
    component_sigma = np.sqrt(squares / seeds)
    np.testing.assert_allclose(component_sigma / sigma, 1.0, atol=0.03)
    fraction = T.resolved_fraction(default)
    assert 0.95 < fraction < 0.995
    np.testing.assert_allclose(np.sqrt(default_squares / seeds) / sigma, math.sqrt(fraction), atol=0.03)
    assert products / lag_squares == pytest.approx(_correlation_reference(spectrum == "dryden"), abs=0.04)


def _line_spectra(spec, seeds, lines, points, spacing):
    """Periodograms (Hann window, one-sided: they integrate to the variance) of the
    longitudinal and the two lateral components along ``lines`` lines per seed, each in a
    random direction through a random origin.  Returns k1 and, per line, E11 and E22
    (arrays (seeds * lines, k1))."""
    window = np.hanning(points)
    norm = 2.0 * spacing / (2.0 * np.pi * np.sum(window**2))
    k1 = 2.0 * np.pi * np.fft.rfftfreq(points, spacing)
    along = np.arange(points) * spacing
    rng = np.random.default_rng(5)
    e11, e22 = [], []
    for s in range(seeds):
        params = T.realize(spec, wind_key(11, s))
        frames = np.linalg.qr(rng.normal(size=(lines, 3, 3)))[0]  # columns: the line's direction, two normals
        origins = rng.uniform(-1e3, 1e3, (lines, 1, 3))
        pos = origins + along[None, :, None] * frames[:, None, :, 0]
        u = np.asarray(_velocity_at(params, jnp.asarray(pos.reshape(-1, 3)))).reshape(lines, points, 3)
        u = np.einsum("lpi,lij->lpj", u - np.asarray(spec.mean_velocity), frames)  # components in the line's frame
        p = norm * np.abs(np.fft.rfft(window[None, :, None] * u, axis=1)) ** 2
        e11.append(p[:, :, 0])
        e22.append(0.5 * (p[:, :, 1] + p[:, :, 2]))
    return k1, np.concatenate(e11), np.concatenate(e22)


def _band_limited(k1, spec, which):
    """E11 (``which`` 0) or E22 (1) of the band-limited field: the integrals of E(k) from k1
    to the band's top only (the standard's E11 and E22 integrate to infinity)."""
    top = float(spec.shell_edges[-1])
    out = []
    for k in np.atleast_1d(k1):
        q = np.geomspace(k, top, 4001)
        e = T.energy_spectrum(q, float(spec.sigma), float(spec.length_scale), float(spec.dryden))
        weight = (1 - k**2 / q**2) if which == 0 else 0.5 * (1 + k**2 / q**2)
        out.append(np.trapezoid(e * weight, np.log(q)))
    return np.array(out)


@pytest.mark.parametrize("spectrum", ["von_karman", "dryden"])
def test_one_dimensional_spectra_match_the_standard_over_two_decades(spectrum):
    """Band k L from 0.1 to 200 (128 modes).  Over k1 L from 0.1 to 10 (3 bins per decade)
    the sampled E11 and E22 are compared with the standard's; from 10 to 100, where the
    band's top (no wave shorter than 2 pi / 200 L) bends them down, with the band-limited
    field's (the same integrals of E stopped at the band's top).

    A line's spectrum in a bin is the few modes whose projection on the line falls in it; at
    low k1 these are the energetic modes near k L = 1 seen almost side on, so one line's bin
    estimate scatters by about 85 %.  Each seed's estimate is the mean of its lines (32
    coarse, 12 fine, in random directions: nearly independent projections of its modes), and
    the standard error is that of the 40 seed means, computed here (1.2 to 2.8 % per bin)
    and asserted under 4 %.
    Biases against the standard's spectra: the waves above k L = 200 missing from E11 near
    k1 L = 10 (under 1.5 %), aliasing into the coarse lines (Nyquist 10 / L: under 3 % at k1
    L = 1 for von Karman, 1.4 % for Dryden; the fine lines' Nyquist, 240 / L, is above every
    wave).  The 10 % bound is 2.5 standard errors beyond them where the scatter is largest."""
    length_ft = 1000.0
    prob = _problem({"wind.turbulence.spectrum": spectrum, "wind.turbulence.modes": 128,
                     "wind.turbulence.sigma_fts": 5.0, "wind.turbulence.length_scale_ft": length_ft,
                     "wind.turbulence.max_wavelength_ft": 2 * math.pi * length_ft / 0.1,
                     "wind.turbulence.min_wavelength_ft": 2 * math.pi * length_ft / 200.0})
    spec = prob.model.wind
    sigma, length, dryden = float(spec.sigma), float(spec.length_scale), float(spec.dryden)
    edges = np.geomspace(0.1, 100.0, 10)
    seeds, got = 40, []
    # Coarse lines (Nyquist 10/L, 1024 points) for the lowest decade, fine ones (Nyquist 240/L) above it.
    for (lo, hi), lines, points, nyquist in (((0, 3), 32, 1024, 10.0), ((3, 9), 12, 2048, 240.0)):
        k1, e11, e22 = _line_spectra(spec, seeds, lines, points, math.pi / (nyquist / length))
        for b in range(lo, hi):
            sel = (k1 * length >= edges[b]) & (k1 * length < edges[b + 1])
            assert sel.sum() >= 3
            if edges[b] < 9.99:
                ref11 = T.longitudinal_spectrum(k1[sel], sigma, length, dryden).mean()
                ref22 = T.lateral_spectrum(k1[sel], sigma, length, dryden).mean()
            else:
                ref11, ref22 = _band_limited(k1[sel], spec, 0).mean(), _band_limited(k1[sel], spec, 1).mean()
            per_seed = [(e[:, sel].mean(axis=1) / ref).reshape(seeds, lines).mean(axis=1) for e, ref in ((e11, ref11), (e22, ref22))]
            stderr = max(np.std(x, ddof=1) for x in per_seed) / math.sqrt(seeds)
            got.append((round(edges[b], 3), per_seed[0].mean(), per_seed[1].mean(), stderr))
    ratios, stderrs = np.array([g[1:3] for g in got]), np.array([g[3] for g in got])
    assert np.all(stderrs < 0.04), got
    assert np.all(np.abs(ratios - 1.0) < 0.10), got


# ------------------------------------------------------------------ realizations


def test_vmap_over_seeds_equals_a_loop_and_intensity_only_scales_the_field():
    spec = _problem({"wind.turbulence.modes": 48}).model.wind
    keys = jnp.stack([wind_key(4, i) for i in range(5)])
    pos = jnp.array([1.0, -2.0, 0.5])
    at = jax.jit(lambda spec, k: T.sample(T.realize(spec, k), pos, 3.0))
    batched = jax.jit(jax.vmap(at, in_axes=(None, 0)))(spec, keys)
    for i in range(5):
        for a, b in zip(at(spec, keys[i]), batched):
            np.testing.assert_array_equal(a, b[i])
    assert len({float(v) for v in batched.velocity[:, 0]}) == 5
    # Common random numbers: severe is the moderate realization scaled by sigma_severe / sigma_moderate.
    severe = _problem({"wind.turbulence.modes": 48, "wind.turbulence.intensity": "severe"}).model.wind
    u_mod = at(spec, keys[0]).velocity - spec.mean_velocity
    u_sev = at(severe, keys[0]).velocity - severe.mean_velocity
    np.testing.assert_allclose(u_sev, u_mod * 22.1 / 8.0, rtol=1e-12)


@pytest.mark.parametrize("modes", [37, 256])
def test_the_mode_sums_do_not_depend_on_the_batch(modes):
    # The sums over the modes are XLA dot products: their association must be a function of
    # the number of modes alone, or a flight's numbers would depend on its chunk's size.
    spec = _problem({"wind.turbulence.modes": modes}).model.wind
    fields = jax.jit(jax.vmap(lambda k: T.realize(spec, k)))(jnp.stack([wind_key(2, i) for i in range(64)]))
    rng = np.random.default_rng(5)
    pos, t = jnp.asarray(rng.uniform(-300.0, 300.0, (64, 3))), jnp.asarray(rng.uniform(0.0, 50.0, 64))
    query = jax.jit(jax.vmap(T.sample))
    full = query(fields, pos, t)
    for n in (1, 3, 17):
        part = query(jax.tree_util.tree_map(lambda a: a[:n], fields), pos[:n], t[:n])
        for a, b in zip(part, full):
            np.testing.assert_array_equal(a, b[:n])
    single = jax.jit(T.sample)(jax.tree_util.tree_map(lambda a: a[5], fields), pos[5], t[5])
    for a, b in zip(single, full):
        np.testing.assert_array_equal(a, b[5])


def test_a_realization_vmapped_over_sigma_alone_is_the_single_flights_bit_for_bit():
    # A sweep over intensity vmaps sigma while L stays one scalar: XLA then reassociated
    # (constant * sigma^2) * L into sigma^2 * (constant * L), which a single flight never does.
    spec = _problem({"wind.turbulence.modes": 16, "wind.turbulence.intensity": "severe"}).model.wind
    sigmas = jnp.stack([spec.sigma * 0.5, spec.sigma])
    keys = jnp.stack([wind_key(0, i) for i in range(4)])
    one = jax.jit(T.realize)
    # The spec is an argument (a closed-over one is constant-folded, another program again).
    at_sigma = jax.vmap(lambda spec, s, k: T.realize(spec._replace(sigma=s), k), in_axes=(None, 0, 0))
    batched = jax.jit(at_sigma)(spec, sigmas[jnp.array([1, 1, 1, 1])], keys)
    for i in range(4):
        for a, b in zip(one(spec, keys[i]), batched):
            np.testing.assert_array_equal(a, b[i])


def test_float32_flies_the_float64_realization():
    p64 = _problem({"wind.turbulence.modes": 16})
    p32 = _problem({"wind.turbulence.modes": 16, "simulation.dtype": "float32"})
    f64, f32 = T.realize(p64.model.wind, wind_key(0, 2)), T.realize(p32.model.wind, wind_key(0, 2))
    assert f32.wavevector.dtype == jnp.float32
    np.testing.assert_allclose(f32.wavevector, f64.wavevector, rtol=1e-6)
    np.testing.assert_allclose(f32.amplitude, f64.amplitude, rtol=1e-6)


# ------------------------------------------------------------------ configs and bad input


BAD_TURBULENCE = [
    ("spectrum", "kolmogorov", "'von_karman', 'dryden'"),
    ("intensity", "extreme", "'light', 'moderate', 'severe'"),
    ("sigma_fts", 0.0, 'a number > 0, or "standard"'),
    ("sigma_fts", -2.0, 'a number > 0, or "standard"'),
    ("length_scale_ft", 0.0, 'a number > 0, or "standard"'),
    ("modes", 0, "an integer >= 1"),
    ("min_wavelength_ft", 2e5, "below max_wavelength_ft"),
    ("altitude_ft", 5.0, 'a number >= 10.0, or "atmosphere"'),
]


@pytest.mark.parametrize("key, value, needle", BAD_TURBULENCE)
def test_bad_turbulence_settings_are_one_message(key, value, needle):
    with pytest.raises(ConfigError) as err:
        config.load(SCANEAGLE, {"wind.model": "turbulence", f"wind.turbulence.{key}": value})
    assert f"[wind.turbulence] {key}" in str(err.value) and needle in str(err.value)


def test_standard_turbulence_at_sea_level_needs_a_height():
    with pytest.raises(ConfigError, match="at least 10 ft"):
        config.load(SCANEAGLE, {"wind.model": "turbulence", "atmosphere.altitude_ft": 0.0})
    # Either an explicit height or explicit sigma and L make it well defined.
    config.load(SCANEAGLE, {"wind.model": "turbulence", "atmosphere.altitude_ft": 0.0, "wind.turbulence.altitude_ft": 50.0})
    config.load(SCANEAGLE, {"wind.model": "turbulence", "atmosphere.altitude_ft": 0.0, "wind.turbulence.sigma_fts": 3.0,
                            "wind.turbulence.length_scale_ft": 200.0})


@pytest.mark.parametrize("model, needle", [(["turbulence", "turbulence"], "distinct"), ([], "non-empty"),
                                           (["turbulence", "hurricane"], "'turbulence'")])
def test_bad_model_lists_are_refused(model, needle):
    with pytest.raises(ConfigError, match=needle):
        config.load(SCANEAGLE, {"wind.model": model})


@pytest.mark.parametrize("key, value, needle", BAD_TURBULENCE)
def test_bad_turbulence_on_the_command_line_exits_2_with_one_message(key, value, needle, capsys, tmp_path):
    out = tmp_path / "never"
    text = f'"{value}"' if isinstance(value, str) else repr(value)
    assert main(["sweep", str(CONFIGS / "turbulence.toml"), "--set", f"wind.turbulence.{key}={text}",
                 "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"[wind.turbulence] {key}" in err and needle in err and "Traceback" not in err and not out.exists()
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("key, values, changed", [
    ("wind.turbulence.altitude_ft", [300.0, 5000.0], ("sigma", "length_scale")),
    ("wind.turbulence.length_scale_ft", [500.0, 1000.0], ("length_scale",)),
    ("wind.turbulence.sigma_fts", [2.0, 6.0], ("sigma",)),
    ("wind.turbulence.spectrum", ["von_karman", "dryden"], ("dryden", "length_scale")),  # the standard L: 2,500 / 1,750 ft
])
def test_turbulence_settings_are_ordinary_sweep_axes(key, values, changed):
    p = grid.plan(config.load(CONFIGS / "turbulence.toml", {"sweep.axes": {key: values}}))
    (axis, _) = p.axes
    names = {f"wind.{f}" for f in T.TurbulenceSpec._fields}
    paths = [".".join(str(getattr(k, "name", k)) for k in path) for path, _ in
             jax.tree_util.tree_flatten_with_path(p.problem.model)[0]]
    assert {paths[i] for i in axis.leaves} == {f"wind.{f}" for f in changed} and names >= {paths[i] for i in axis.leaves}
    # The density altitude is one too: it moves the air density and, by default, the standard's sigma and L.
    p = grid.plan(config.load(CONFIGS / "turbulence.toml", {"sweep.axes": {"atmosphere.altitude_ft": [500.0, 15000.0]}}))
    paths_changed = {paths[i] for i in p.axes[0].leaves}
    assert {"aircraft.rho_bar", "wind.sigma", "wind.length_scale"} <= paths_changed


def test_turbulence_config_sweeps_every_strategy_over_the_three_intensities():
    p = grid.plan(config.load(CONFIGS / "turbulence.toml"))
    assert p.dims == ("strategy", "intensity", "seed", "heading")
    (axis, _) = p.axes
    assert axis.values == ("light", "moderate", "severe") and len(axis.leaves) == 1
    (leaf,) = axis.leaves.values()
    np.testing.assert_allclose(np.asarray(leaf) * p.problem.scales.speed_fts, [4.6, 8.0, 22.1])
    assert set(p.strategies) == set(config.load(CONFIGS / "paper.toml")["sweep"]["strategies"])


def test_an_axis_that_changes_the_number_of_modes_is_refused():
    cfg = config.load(SCANEAGLE, {"wind.model": "turbulence", "sweep.axes": {"wind.turbulence.modes": [16, 32]}})
    with pytest.raises(ConfigError, match="changes the shape of a parameter"):
        grid.plan(cfg)


# ------------------------------------------------------------------ flights

SMALL = {
    "wind.model": ["boundary_layer", "turbulence"], "wind.turbulence.modes": 16, "simulation.duration_s": 40.0,
    "sweep.strategies": ["reference", "airspeed+heading"], "sweep.headings_deg": [0.0, 120.0], "sweep.seeds": 2,
    "sweep.axes": {"wind.turbulence.intensity": ["light", "severe"]}, "sweep.values_per_chunk": 1,
}


@pytest.fixture(scope="module")
def turbulence_sweep():
    return api.sweep(CONFIGS / "turbulence.toml", SMALL, progress="quiet")


def test_turbulence_sweep_equals_single_flights_and_is_invariant_to_the_device_count(turbulence_sweep):
    ds = turbulence_sweep
    assert np.all(ds["nonfinite_steps"].values == 0)
    flight = {k: v for k, v in SMALL.items() if not k.startswith("sweep.")}
    # Bit for bit (a closed loop amplifies a last-bit difference to 1e-3 in 40 s), at every point.
    for strategy in SMALL["sweep.strategies"]:
        for seed, heading in ((0, 0.0), (1, 120.0)):
            r = api.simulate(CONFIGS / "turbulence.toml", {**flight, "guidance.strategy": strategy, "simulation.heading_deg": heading,
                                                           "wind.turbulence.intensity": "severe"}, seed_index=seed)
            assert float(ds["mean_power"].sel(strategy=strategy, intensity="severe", seed=seed, heading=heading)) == r.mean_power
    # Severe turbulence changes the flight from light: the sweep is not flying one field.
    light = ds["mean_power"].sel(intensity="light").values
    assert not np.allclose(light, ds["mean_power"].sel(intensity="severe").values, rtol=1e-3)
    # One device: twice the batch per program, so the mode sums run on other shapes; the numbers do not move.
    other = api.sweep(CONFIGS / "turbulence.toml", SMALL, progress="quiet", devices=1)
    for name in ("mean_power", "energy_corrected_power", "final_heading_deg"):
        np.testing.assert_array_equal(other[name].values, ds[name].values)


def test_modes_beyond_the_memory_available_exit_2_before_anything_is_allocated(monkeypatch, capsys):
    """A flight holds about 195 bytes per mode (measured): with 1 GiB available, 10 million
    modes (1.8 GiB) are refused at validation, naming the most that fit."""
    from uavwind import cli, runtime

    monkeypatch.setattr(runtime, "memory_bytes", lambda: 2**30)
    args = ["simulate", str(CONFIGS / "turbulence.toml"), "--set", "wind.turbulence.modes=10000000"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "modes" in err and f"at most {2**30 // 195:,} on this machine" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("overrides", [
    {"sweep.seeds": 100_000_000},  # the 400-million-flight chunks
    {"wind.turbulence.modes": 4096, "sweep.seeds": 200},  # 0.8 MB per flight
])
def test_a_chunk_beyond_the_memory_available_is_refused_by_the_dry_run_and_the_run(monkeypatch, capsys, tmp_path, overrides):
    from uavwind import cli, runtime

    monkeypatch.setattr(runtime, "memory_bytes", lambda: 2**30)
    sets = sum((["--set", f"{k}={v}"] for k, v in overrides.items()), [])
    for flag in ("--dry-run", "--quiet"):
        out = tmp_path / flag.strip("-")
        assert cli.main(["sweep", str(CONFIGS / "turbulence.toml"), "--out", str(out), flag] + sets) == 2
        err = capsys.readouterr().err
        assert "GiB of memory" in err and "values_per_chunk" in err and len(err.strip().splitlines()) == 1
        assert not out.exists()
