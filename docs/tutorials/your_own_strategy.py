# %% [markdown]
# # Your own strategy in turbulence
#
# A strategy is a function: it receives what the sensor model measures (never the true state)
# and returns a command and the numerical events to count.  This tutorial writes one,
# registers it, and evaluates it against the paper's `airspeed+heading` in MIL-F-8785C
# moderate turbulence, on both measures of benefit.  (Executed each time the documentation is
# built.)
#
# The strategy is the glider pilot's speed-to-fly rule (MacCready): slow down in rising air,
# speed up in sinking air, `V_c = V_ref - k w_h`, with the measured vertical wind `w_h`
# (normalized by V_n, positive up).  Everything inside a flight is normalized
# ([Concepts](../concepts.md)), so `k` is dimensionless.

# %%
import tempfile
from pathlib import Path

import jax.numpy as jnp
import matplotlib.pyplot as plt
import pandas as pd

import uavwind
from uavwind import guidance
from uavwind.config import CONFIG_DIR
from uavwind.guidance import GuidanceEvents
from uavwind.model.aircraft import v_min

GAIN = 2.0  # dV_c per unit of vertical wind (both / V_n)


@guidance.register("speed_to_fly")
def speed_to_fly(measurement, context):
    """Fly slower than V_ref in rising air and faster in sinking air, at the initial heading."""
    lift = measurement.wind.velocity[2]  # the measured vertical wind, / V_n
    aircraft = context.aircraft
    airspeed = jnp.clip(context.reference.airspeed - GAIN * lift, v_min(aircraft), aircraft.v_max)
    return context.reference._replace(airspeed=airspeed), GuidanceEvents.none()


print(guidance.get("speed_to_fly"))

# %% [markdown]
# Registered, it is a strategy like the built-in ones: `[guidance] strategy = "speed_to_fly"`
# in a config, or a name in `[sweep] strategies`.  One flight first, in the moderate
# turbulence of `configs/turbulence.toml` (von Karman, 256 random Fourier modes, sigma 8 ft/s at
# the default 15,000 ft):

# %%
TURBULENCE = CONFIG_DIR / "turbulence.toml"
moderate = {"wind.turbulence.intensity": "moderate", "simulation.duration_s": 300.0}
for strategy in ("reference", "speed_to_fly"):
    r = uavwind.simulate(TURBULENCE, {**moderate, "guidance.strategy": strategy})
    print(f"{strategy:>13}: mean power {r.mean_power:.5f}, energy-corrected {r.energy_corrected_power:.5f}"
          f"  (normalized; final airspeed {r.final_state['airspeed_fts']:.1f} ft/s)")

# %% [markdown]
# ## Against the paper's strategy
#
# A small sweep: 6 headings x 4 wind seeds, 300 s flights, every strategy flying the same
# realizations (common random numbers), so each benefit is a paired difference with its 95 %
# interval over seeds.

# %%
out = Path(tempfile.mkdtemp()) / "speed_to_fly"
ds = uavwind.sweep(
    TURBULENCE,
    {"simulation.duration_s": 300.0,
     "sweep.strategies": ["reference", "airspeed+heading", "speed_to_fly"],
     "sweep.headings_deg": {"start": 0.0, "stop": 360.0, "step": 60.0},
     "sweep.seeds": 4,
     "sweep.axes": {"wind.turbulence.intensity": ["moderate"]}},
    out=out, progress="quiet", figures=False,
)
summary = pd.read_csv(out / "summary.csv")
# Against the reference flown through the same wind (the other reference is the no-wind trim power).
table = summary.query("reference == 'in_wind' and strategy != 'reference'")
table = table[["measure", "strategy", "benefit_pct", "ci_low_pct", "ci_high_pct"]]
table

# %%
fig, ax = plt.subplots(figsize=(6, 3.2))
for i, (measure, rows) in enumerate(table.groupby("measure", sort=False)):
    x = [j + 0.35 * i for j in range(len(rows))]
    err = [rows.benefit_pct - rows.ci_low_pct, rows.ci_high_pct - rows.benefit_pct]
    ax.bar(x, rows.benefit_pct, width=0.35, yerr=err, capsize=4, label=measure)
    ax.set_xticks([j + 0.175 for j in range(len(rows))], rows.strategy)
ax.axhline(0.0, color="k", lw=0.5)
ax.set_ylabel("benefit over reference [%]")
ax.set_title("MIL moderate turbulence, 6 headings x 4 seeds, 300 s")
ax.legend()
plt.show()

# %% [markdown]
# Read the energy-corrected bars: the paper's measure credits altitude and airspeed spent as a
# saving.  With the paper's rate limits (C_L 0.3 per s, bank 10 deg/s) and an update every 4 s,
# neither strategy acts at the gust's timescale; the [Strategies](../strategies.md) page has the
# ones that do (`gust_soaring`, acting at 10 Hz, and its tuning by `uavwind tune`), and the
# [Report](../report.md) what they harvest.  To give your strategy a numeric option that can be
# a sweep axis, or a state that rides in the flight's carry, write it as a class: see
# [Extending uavwind](../extending.md).
