"""Spectral turbulence: a frozen random-Fourier-mode field with the von Karman or Dryden
spectrum and the intensities and length scales of MIL-F-8785C / MIL-HDBK-1797 (NOTES 7).

    W(r, t) = U + sum_n c_n cos(k_n . (r - U_a t) + phi_n)

(Kraichnan 1970; kinematic simulation, Fung, Hunt, Malik & Perkins, J. Fluid Mech. 236,
1992).  U is the mean wind and U_a = U (Taylor's frozen-turbulence hypothesis: the field is
carried with the mean wind) or 0 (``frozen``: fixed to the ground).  Mode n has

* a wavenumber |k_n| drawn log-uniformly in the n-th of ``modes`` log-spaced shells between
  2 pi / max_wavelength and 2 pi / min_wavelength, and a direction uniform on the sphere;
* an amplitude |c_n| = 2 sqrt(E(|k_n|) |k_n| Delta ln k), so that the mode's kinetic energy
  |c_n|^2 / 4 is an unbiased estimate of the integral of E(k) over its shell: averaged over
  realizations the field has exactly the 3-D energy spectrum E(k) in the resolved band;
* a direction of c_n perpendicular to k_n at a uniform angle (so every mode, and the field,
  is divergence-free) and a uniform phase phi_n.

E(k) is the isotropic spectrum whose one-dimensional spectra are the standard's:

    von Karman  E(k) = 55 / (9 pi) sigma^2 L x^4 / (1 + x^2)^(17/6),  x = a L k,
                a = Gamma(1/3) / (sqrt(pi) Gamma(5/6)) = 1.33904 (the standard's 1.339)
    Dryden      E(k) = 8 / pi sigma^2 L x^4 / (1 + x^2)^3,           x = L k

(from E11(k1) = 2 sigma^2 L / pi (1 + (a L k1)^2)^(-5/6), resp. (1 + (L k1)^2)^(-1), by
E = k^3 d/dk (k^-1 dE11/dk) / 2; the lateral spectra follow and equal the standard's).  The
field's variance per component is sigma^2 times the fraction of the spectrum the band
resolves (``resolved_fraction``; 0.99 for the defaults at 15,000 ft, von Karman).

The wind, its gradient -sum_n c_n k_n^T sin(.) and its time rate -G U_a are sums over modes
in closed form, the sums over the modes as dot products, and the phases'
sines and cosines are polynomials (``trig.sincos``: within 2 ulp of libm's, and vectorized
where libm's are scalar calls; benchmarks/README.md).

Intensity and length scale (``standard_turbulence``), h the height above ground [ft]:

* below 1,000 ft (the low-altitude model of MIL-F-8785C and MIL-HDBK-1797): sigma_w = 0.1 W20
  with W20 the wind at 20 ft, 15 / 30 / 45 kt for light / moderate / severe, and L_w = h;
* above 2,000 ft (MIL-F-8785C Figure 7, the probability-of-exceedance curves, with the
  values JSBSim's ``FGWinds`` tabulates): sigma from the curve of probability 1e-2 (light), 1e-3
  (moderate) or 1e-5 (severe), interpolated linearly in altitude; L = 2,500 ft (von Karman)
  or 1,750 ft (Dryden), isotropic;
* between, both blended linearly in h from their values at 1,000 and 2,000 ft (MATLAB's
  Aerospace Toolbox form; JSBSim blends toward the table's value at the current h instead).

Departure from the standard, below 2,000 ft: there the standard's turbulence is
anisotropic (sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4 and L_u = L_v =
h / (0.177 + 0.000823 h)^1.2), which no isotropic divergence-free field has.  This field
takes the vertical component's sigma_w and L_w (the vertical gusts are what gust soaring
harvests); the horizontal components get the same, weaker and shorter, turbulence.  Set
``sigma_fts`` and ``length_scale_ft`` to choose otherwise.  The field is homogeneous:
sigma and L are those of the configured height, not of the aircraft's current one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from uavwind.numerics import dot, matvec
from uavwind import runtime
from uavwind.settings import boolean, choice, integer, number, number_or
from uavwind.trig import sincos
from uavwind.wind.base import PHASE_READS, WindModel, WindSample, horizontal_unit, phase_limit, register, stream

NAME = "turbulence"
SPECTRA = ("von_karman", "dryden")
INTENSITIES = ("light", "moderate", "severe")

# a = Gamma(1/3) / (sqrt(pi) Gamma(5/6)) makes the von Karman E11 integrate to sigma^2 exactly.
VON_KARMAN_A = math.gamma(1.0 / 3.0) / (math.sqrt(math.pi) * math.gamma(5.0 / 6.0))

# MIL-F-8785C low-altitude model: W20, the wind speed at 20 ft, per intensity [kt].
W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
# MIL-F-8785C Figure 7 (the rows of JSBSim's FGWinds POE_Table): sigma [ft/s] against
# altitude [ft] on the curves of probability of exceedance 1e-2, 1e-3 and 1e-5.
POE_ALTITUDE_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0, 55000.0, 65000.0, 75000.0, 80000.0)
POE_SIGMA_FTS = {
    "light": (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),  # 1e-2
    "moderate": (8.6, 9.6, 10.6, 10.1, 8.0, 6.6, 5.0, 4.2, 2.7, 0.0, 0.0, 0.0),  # 1e-3
    "severe": (15.6, 17.6, 23.0, 23.6, 22.1, 20.0, 16.0, 15.1, 12.1, 7.9, 6.2, 5.1),  # 1e-5
}
HIGH_ALTITUDE_LENGTH_FT = {"von_karman": 2500.0, "dryden": 1750.0}
LOW_ALTITUDE_FT, HIGH_ALTITUDE_FT = 1000.0, 2000.0
MIN_ALTITUDE_FT = 10.0  # the low-altitude model's lower limit (L_w = h)


def standard_turbulence(altitude_ft: float, intensity: str, spectrum: str, scales) -> tuple[float, float]:
    """``(sigma [ft/s], L [ft])`` of the standard at height ``altitude_ft`` above ground
    (module docstring; the vertical component below 2,000 ft); ``scales`` (a
    ``normalization.Scales``) converts the standard's knots."""
    if altitude_ft < MIN_ALTITUDE_FT:
        raise ValueError(f"the standard's turbulence is defined from {MIN_ALTITUDE_FT:g} ft above ground")

    def low(h):
        return 0.1 * scales.knots_to_fts(W20_KNOTS[intensity]), h

    def high(h):
        return float(np.interp(h, POE_ALTITUDE_FT, POE_SIGMA_FTS[intensity])), HIGH_ALTITUDE_LENGTH_FT[spectrum]

    if altitude_ft <= LOW_ALTITUDE_FT:
        return low(altitude_ft)
    if altitude_ft >= HIGH_ALTITUDE_FT:
        return high(altitude_ft)
    w = (altitude_ft - LOW_ALTITUDE_FT) / (HIGH_ALTITUDE_FT - LOW_ALTITUDE_FT)
    (s0, l0), (s1, l1) = low(LOW_ALTITUDE_FT), high(HIGH_ALTITUDE_FT)
    return (1 - w) * s0 + w * s1, (1 - w) * l0 + w * l1


class TurbulenceSpec(NamedTuple):
    """Normalized settings of the field (one per sweep point).

    Attributes:
        sigma: standard deviation of each component / V_n (of the full spectrum).
        length_scale: L / (V_n^2 / g).
        dryden: 1.0 for the Dryden spectrum, 0.0 for von Karman.
        shell_edges: (modes + 1,) log-spaced wavenumber shell edges, per normalized length.
        mean_velocity: (3,) mean wind U / V_n.
        advection: (3,) the velocity the field is carried with: U, or 0 when frozen.
    """

    sigma: jnp.ndarray
    length_scale: jnp.ndarray
    dryden: jnp.ndarray
    shell_edges: jnp.ndarray
    mean_velocity: jnp.ndarray
    advection: jnp.ndarray


class TurbulenceField(NamedTuple):
    """One realization: ``wavevector`` k_n (M, 3), ``amplitude`` c_n (M, 3), ``phase`` (M,)
    and the spec's mean velocity and advection."""

    wavevector: jnp.ndarray
    amplitude: jnp.ndarray
    phase: jnp.ndarray
    mean_velocity: jnp.ndarray
    advection: jnp.ndarray


def energy_spectrum(k, sigma, length_scale, dryden):
    """E(k) of the von Karman (``dryden`` 0) or Dryden (1) spectrum (module docstring);
    ``integral E dk = 3 sigma^2 / 2``.  Works on NumPy and JAX arrays alike."""
    x_vk = VON_KARMAN_A * length_scale * k
    x_dr = length_scale * k
    # sigma^2 L first, the constant after: XLA rewrites (x * constant) * y into
    # x * (constant * y) where x is an array and y a broadcast scalar, i.e. in a sweep that
    # vmaps sigma but not L, never in a single flight (all three scalars), so the last bits
    # of a sweep's flight would differ from the same flight alone.
    sigma2_l = sigma**2 * length_scale
    von_karman = sigma2_l * (55.0 / (9.0 * np.pi)) * x_vk**4 / (1.0 + x_vk**2) ** (17.0 / 6.0)
    dryden_e = sigma2_l * (8.0 / np.pi) * x_dr**4 / (1.0 + x_dr**2) ** 3
    return dryden * dryden_e + (1.0 - dryden) * von_karman


def longitudinal_spectrum(k1, sigma, length_scale, dryden):
    """The standard's one-sided 1-D longitudinal spectrum E11(k1) [integral over k1 > 0 is sigma^2]."""
    vk = 2.0 * sigma**2 * length_scale / np.pi / (1.0 + (VON_KARMAN_A * length_scale * k1) ** 2) ** (5.0 / 6.0)
    dr = 2.0 * sigma**2 * length_scale / np.pi / (1.0 + (length_scale * k1) ** 2)
    return dryden * dr + (1.0 - dryden) * vk


def lateral_spectrum(k1, sigma, length_scale, dryden):
    """The standard's one-sided 1-D lateral spectrum E22(k1) (integral sigma^2)."""
    x = VON_KARMAN_A * length_scale * k1
    vk = sigma**2 * length_scale / np.pi * (1.0 + 8.0 / 3.0 * x**2) / (1.0 + x**2) ** (11.0 / 6.0)
    y = length_scale * k1
    dr = sigma**2 * length_scale / np.pi * (1.0 + 3.0 * y**2) / (1.0 + y**2) ** 2
    return dryden * dr + (1.0 - dryden) * vk


def resolved_fraction(spec: TurbulenceSpec, points: int = 20_001) -> float:
    """The fraction of the variance sigma^2 that the band of ``spec`` resolves (quadrature)."""
    edges = np.asarray(spec.shell_edges, float)
    k = np.geomspace(edges[0], edges[-1], points)
    e = energy_spectrum(k, float(spec.sigma), float(spec.length_scale), float(spec.dryden))
    integral = np.trapezoid(e * k, np.log(k))
    return float(integral / (1.5 * float(spec.sigma) ** 2))


def realize(spec: TurbulenceSpec, key) -> TurbulenceField:
    """Draw the modes of one realization from ``key``.

    The draws do not depend on sigma, L or the spectrum (only on the shells), so one key
    gives the same wave vectors, directions and phases at every intensity and length scale:
    common random numbers along those sweep axes.
    """
    dtype = jnp.result_type(spec.sigma)
    modes = spec.shell_edges.shape[0] - 1
    # Drawn in float64 whatever the run dtype, so float32 and float64 fly the same realization (to
    # float32 rounding: the spec's band, sigma and L arrive in the run dtype).
    u = jax.random.uniform(stream(key, NAME), (modes, 5), dtype=jnp.float64)
    edges = spec.shell_edges.astype(jnp.float64)
    log_lo, log_hi = jnp.log(edges[:-1]), jnp.log(edges[1:])
    k = jnp.exp(log_lo + (log_hi - log_lo) * u[:, 0])
    cos_polar = 2.0 * u[:, 1] - 1.0
    sin_polar = jnp.sqrt(jnp.maximum(0.0, 1.0 - cos_polar**2))
    azimuth, polarization, phase = (2.0 * jnp.pi * u[:, j] for j in (2, 3, 4))
    sa, ca = jnp.sin(azimuth), jnp.cos(azimuth)
    unit_k = jnp.stack([sin_polar * ca, sin_polar * sa, cos_polar], axis=-1)
    # Two unit vectors perpendicular to k (azimuthal and polar), never degenerate.
    e1 = jnp.stack([-sa, ca, jnp.zeros_like(sa)], axis=-1)
    e2 = jnp.stack([cos_polar * ca, cos_polar * sa, -sin_polar], axis=-1)
    direction = jnp.cos(polarization)[:, None] * e1 + jnp.sin(polarization)[:, None] * e2
    spectrum = energy_spectrum(k, spec.sigma.astype(jnp.float64), spec.length_scale.astype(jnp.float64),
                               spec.dryden.astype(jnp.float64))
    magnitude = 2.0 * jnp.sqrt(spectrum * k * (log_hi - log_lo))
    wavevector = (k[:, None] * unit_k).astype(dtype)
    amplitude = (magnitude[:, None] * direction).astype(dtype)
    return TurbulenceField(
        wavevector=wavevector,
        amplitude=amplitude,
        phase=phase.astype(dtype),
        mean_velocity=spec.mean_velocity,
        advection=spec.advection,
    )


def sample(params: TurbulenceField, position, time) -> WindSample:
    """Wind, gradient and time rate at ``position`` (3,) and ``time``: sums over the modes."""
    p = params
    carried = position - p.advection * time  # Taylor: W(r, t) = U + w(r - U_a t)
    theta = dot(p.wavevector, carried) + p.phase
    s, c = sincos(theta)
    # The sums over the modes as dot products: XLA's dot kernel reads the modes once, where
    # elementwise sums would materialize the (modes, 9) terms of the gradient first
    # (benchmarks/turbulence_cost.py).  The kernel's association depends on the number of
    # modes only, not on the batch or the device (tests/test_turbulence.py).
    # HIGHEST: on a GPU the default float32 matmul would round to TF32 (no effect on the CPU).
    velocity = p.mean_velocity + jnp.matmul(c, p.amplitude, precision=jax.lax.Precision.HIGHEST)
    gradient = -jnp.matmul((p.amplitude * s[:, None]).T, p.wavevector, precision=jax.lax.Precision.HIGHEST)
    rate = -matvec(gradient, p.advection)
    return WindSample(velocity, gradient, rate)


_STANDARD, _ATMOSPHERE = "standard", "atmosphere"
ALTITUDE_KEY = "atmosphere.altitude_ft"
READS = (ALTITUDE_KEY, *PHASE_READS)

KEYS = {
    "spectrum": choice('turbulence spectrum; "von_karman" or "dryden" (MIL-F-8785C)', lambda: list(SPECTRA),
                       example='"von_karman"', default="von_karman", dim="spectrum"),
    "intensity": choice('turbulence intensity; "light", "moderate" or "severe" (MIL-F-8785C / MIL-HDBK-1797: W20 = 15 / '
                        "30 / 45 kt below 1,000 ft, probability of exceedance 1e-2 / 1e-3 / 1e-5 above 2,000 ft)",
                        lambda: list(INTENSITIES),
                        example='"moderate"', default="moderate", dim="intensity"),
    "sigma_fts": number_or(_STANDARD, 'standard deviation of each component, or "standard" (from intensity and '
                           "altitude_ft) [ft/s]", 0, lo_open=True, example='"standard"', default=_STANDARD),
    "length_scale_ft": number_or(_STANDARD, 'turbulence length scale L, or "standard" (from altitude_ft: L = h below '
                                 "1,000 ft, 2,500 ft von Karman / 1,750 ft Dryden above 2,000 ft) [ft]", 0, lo_open=True,
                                 example='"standard"', default=_STANDARD),
    "altitude_ft": number_or(_ATMOSPHERE, 'height above ground where the standard\'s sigma and L are taken, at least '
                             '10, or "atmosphere" (the density altitude) [ft]', MIN_ALTITUDE_FT,
                             example='"atmosphere"', default=_ATMOSPHERE),
    "modes": integer("number of Fourier modes (one per log-spaced wavenumber shell)", 1, example="256", default=256),
    "min_wavelength_ft": number("shortest wavelength resolved (the band's upper wavenumber 2 pi / it); default 8 spans "
                                "of a 10 ft span, MIL-F-8785C's rotary-gust cutoff pi / (4 b): a point mass feels no "
                                "shorter wave, and the gradients grow as this shrinks [ft]", 0,
                                lo_open=True, example="80.0", default=80.0),
    "max_wavelength_ft": number("longest wavelength resolved [ft]", 0, lo_open=True, example="100000.0", default=1.0e5),
    "mean_speed_fts": number("mean wind speed U [ft/s]", 0, example="20.0", default=20.0),
    "mean_direction_deg": number("direction the mean wind blows toward, clockwise from north [deg]", example="0.0",
                                 default=0.0),
    "frozen": boolean("true: the turbulence is fixed to the ground (zero time rate); false: carried with the mean "
                      "wind (Taylor's hypothesis)", example="false", default=False),
}


def _altitude(table) -> float:
    h = table["altitude_ft"]
    return float(table[ALTITUDE_KEY] if h == _ATMOSPHERE else h)


def check(table) -> list:
    """The band is ordered; the standard's sigma and L need a height of at least 10 ft."""
    problems = []
    if table["min_wavelength_ft"] >= table["max_wavelength_ft"]:
        problems.append(("min_wavelength_ft", table["min_wavelength_ft"],
                         f"below max_wavelength_ft = {table['max_wavelength_ft']}"))
    # The phases k . (r - U_a t) + phi stay inside trig.sincos's range.
    reach_ft, room = phase_limit(table, table["mean_speed_fts"])
    if 2.0 * np.pi / table["min_wavelength_ft"] * reach_ft >= room:
        shortest = 2.0 * np.pi * reach_ft / room
        problems.append(("min_wavelength_ft", table["min_wavelength_ft"],
                         f"at least {shortest:.3g} ft for a {table['simulation.duration_s']:g} s flight (the phases of "
                         "shorter waves leave the range of the polynomial sine, |phase| < 2^19 pi)"))
    if table["modes"] * BYTES_PER_MODE > runtime.memory_bytes():
        most = int(runtime.memory_bytes() // BYTES_PER_MODE)
        problems.append(("modes", table["modes"],
                         f"at most {most:,} on this machine: a flight holds about {BYTES_PER_MODE} bytes per mode "
                         f"({table['modes'] * BYTES_PER_MODE / 2**30:.3g} GiB), and this machine has "
                         f"{runtime.memory_bytes() / 2**30:.3g} GiB available"))
    uses_standard = _STANDARD in (table["sigma_fts"], table["length_scale_ft"])
    if uses_standard and table["altitude_ft"] == _ATMOSPHERE and table[ALTITUDE_KEY] < MIN_ALTITUDE_FT:
        problems.append(("altitude_ft", _ATMOSPHERE,
                         f"a height of at least {MIN_ALTITUDE_FT:g} ft for the standard's sigma and L (the density "
                         f"altitude [atmosphere] altitude_ft is {table[ALTITUDE_KEY]}); set altitude_ft, or sigma_fts "
                         "and length_scale_ft"))
    return problems


def normalize(table, scales) -> TurbulenceSpec:
    """The normalized spec of the ``[wind.turbulence]`` table (NOTES section 1)."""
    sigma, length = table["sigma_fts"], table["length_scale_ft"]
    if _STANDARD in (sigma, length):
        std_sigma, std_length = standard_turbulence(_altitude(table), table["intensity"], table["spectrum"], scales)
        sigma = std_sigma if sigma == _STANDARD else sigma
        length = std_length if length == _STANDARD else length
    k_lo = scales.frequency(2.0 * np.pi / table["max_wavelength_ft"])
    k_hi = scales.frequency(2.0 * np.pi / table["min_wavelength_ft"])
    direction = scales.angle(table["mean_direction_deg"])
    mean = scales.speed(table["mean_speed_fts"]) * np.asarray(horizontal_unit(direction))
    return TurbulenceSpec(
        sigma=jnp.asarray(scales.speed(float(sigma))),
        length_scale=jnp.asarray(scales.length(float(length))),
        dryden=jnp.asarray(1.0 if table["spectrum"] == "dryden" else 0.0),
        shell_edges=jnp.asarray(np.geomspace(k_lo, k_hi, table["modes"] + 1)),
        mean_velocity=jnp.asarray(mean),
        advection=jnp.asarray(np.zeros(3) if table["frozen"] else mean),
    )


RESOLVED_NOTE_BELOW = 0.95


def notes(spec: TurbulenceSpec, scales) -> list:
    """A line when the band resolves under 95 % of the standard's variance (e.g. near the
    ground, where L = h is short against ``min_wavelength_ft``)."""
    fraction = resolved_fraction(spec)
    if fraction >= RESOLVED_NOTE_BELOW:
        return []
    sigma = float(scales.to_fts(spec.sigma))
    return [f"note: [wind.turbulence] the band resolves {100 * fraction:.0f} % of the variance of sigma = {sigma:.2f} ft/s "
            f"(L = {float(scales.to_feet(spec.length_scale)):.0f} ft): the field's sigma is {100 * math.sqrt(fraction):.0f} % "
            "of it; a lower min_wavelength_ft resolves more (and steepens the gradients)"]


# A flight's memory per mode: a single flight of 800,000 modes peaked 117 MB above one of
# 200,000 (the realization and the query's temporaries; measured, benchmarks/README.md).
BYTES_PER_MODE = 195

# A 256-mode flight costs 35.6x a sinusoidal one per step (benchmarks/README.md, issue #16,
# "Turbulence"): the query's cost grows with the modes, the rest of the step does not.
COST_PER_MODE = (35.6 - 1.0) / 256


def step_cost(spec) -> float:
    return 1.0 + COST_PER_MODE * (spec.shell_edges.shape[0] - 1)


def flight_bytes(spec) -> float:
    return BYTES_PER_MODE * (spec.shell_edges.shape[0] - 1)


TURBULENCE = register(WindModel(NAME, realize, sample, normalize, KEYS, check, reads=READS, notes=notes,
                                step_cost=step_cost, flight_bytes=flight_bytes))
