"""The answer of an optimal-control problem: its account, its labelled trajectory, and the
directory ``uavwind optimize --out`` writes (only for a converged solve)."""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from uavwind.errors import OutputError

from uavwind.filenames import OPTIMUM_JSON, OPTIMUM_ZARR  # noqa: F401  (re-exported)
OPTIMUM_FIGURE = "optimum"

# name: (units, long name) of each trajectory variable (``problems``' decode).
VARIABLES = {
    "x_ft": ("ft", "east position"), "y_ft": ("ft", "north position"), "h_ft": ("ft", "altitude above the start"),
    "airspeed_fts": ("ft/s", "airspeed V"), "heading_deg": ("deg", "air-relative heading Psi"),
    "flight_path_deg": ("deg", "air-relative flight-path angle gamma"), "power_hp": ("hp", "power P"),
    "lift_coefficient": ("1", "lift coefficient C_L"), "bank_deg": ("deg", "bank angle mu"),
    "load_factor": ("1", "load factor n = L / (m g)"),
}
# The bounds an account reports as active: (variable, which end, the bound's label).
_BOUNDS = (("load_factor", "max", "load factor"), ("load_factor", "min", "load factor"),
           ("lift_coefficient", "max", "C_L"), ("lift_coefficient", "min", "C_L"), ("bank_deg", "max", "bank"),
           ("bank_deg", "min", "bank"), ("airspeed_fts", "max", "airspeed"), ("airspeed_fts", "min", "airspeed"),
           ("flight_path_deg", "max", "flight path"), ("flight_path_deg", "min", "flight path"),
           ("h_ft", "max", "altitude"))


@dataclass(frozen=True)
class OptimalResult:
    """One solved optimal-control problem.

    Attributes:
        problem: its name (``[optimal] problem``).
        status: IPOPT's return status; ``converged`` whether it met its tolerances.
        iterations, wall_s: IPOPT's iterations and the wall time of the solve [s].
        shear_per_s: the least shear beta* [1/s] (min_shear_loop's objective; ``None`` for
            the other problems).
        loop_time_s: the loop time T [s].
        gain_ft: the energy height h + V^2/(2g) gained over the cycle or window [ft]
            (max_gain_loop's objective).
        energy_corrected_power: window_energy's objective, the least mean energy-corrected
            power (normalized by m g V_n; ``None`` for the other problems); ``_hp`` in hp.
        trajectory: per collocation point, ``time_s`` and the ``VARIABLES``.
        bounds: ``{variable: (lowest, highest)}`` the problem imposed (dimensional).
        method, nodes: the transcription.
        config: the resolved config; versions: package versions.
        transcribed, solution: the ``optimal.Transcribed`` problem and IPOPT's ``Solution``
            (for ``optimal.replay`` and checks; not written).
    """

    problem: str
    status: str
    converged: bool
    iterations: int
    wall_s: float
    shear_per_s: float | None
    loop_time_s: float
    gain_ft: float
    trajectory: dict[str, np.ndarray] = field(repr=False)
    bounds: dict[str, tuple] = field(repr=False)
    method: str = "hermite_simpson"
    nodes: int = 0
    config: dict = field(default_factory=dict, repr=False)
    versions: dict = field(default_factory=dict, repr=False)
    energy_corrected_power: float | None = None
    energy_corrected_power_hp: float | None = None
    transcribed: Any = field(default=None, repr=False, compare=False)
    solution: Any = field(default=None, repr=False, compare=False)

    def active(self, rtol: float = 1e-6) -> dict[str, int]:
        """``{"load factor <= 5": points, ...}``: the bounds met (within ``rtol`` of their
        span) at how many collocation points."""
        out = {}
        for name, end, label in _BOUNDS:
            lo, hi = self.bounds[name]
            value = np.asarray(self.trajectory[name])
            bound = hi if end == "max" else lo
            tol = rtol * max(1.0, abs(hi - lo))
            count = int(np.sum(np.abs(value - bound) <= tol))
            if count:
                out[f"{label} {'<=' if end == 'max' else '>='} {bound:g}"] = count
        return out

    def summary(self) -> str:
        """A short human-readable account."""
        tr = self.trajectory
        rng = lambda k, d: f"{np.min(tr[k]):.{d}f} .. {np.max(tr[k]):.{d}f}"
        points = len(tr["time_s"])
        active = self.active()
        lines = [
            f"{self.problem}: {self.method}, {self.nodes} nodes ({points} points): {self.status} "
            f"in {self.iterations} iterations, {self.wall_s:.1f} s",
            self._objective_line(),
            f"altitude {rng('h_ft', 0)} ft, airspeed {rng('airspeed_fts', 1)} ft/s, load factor {rng('load_factor', 2)}, "
            f"C_L {rng('lift_coefficient', 3)}, bank {rng('bank_deg', 1)} deg",
            "active constraints: " + (", ".join(f"{k} at {n} of {points} points" for k, n in active.items()) or "none"),
        ]
        if not self.converged:
            lines.insert(0, f"NOT CONVERGED ({self.status}): no optimum; nothing below is a result")
        return "\n".join(lines)

    def _objective_line(self) -> str:
        if self.shear_per_s is not None:
            return f"least shear beta* = {self.shear_per_s:.6f} 1/s; loop time {self.loop_time_s:.3f} s"
        rate = f"energy-height change {self.gain_ft:+.3f} ft in {self.loop_time_s:.3f} s ({self.gain_ft / self.loop_time_s:+.5f} ft/s)"
        if self.energy_corrected_power is not None:
            return (f"least mean energy-corrected power {self.energy_corrected_power:.6f} (normalized) = "
                    f"{self.energy_corrected_power_hp:.4f} hp over the window; {rate}")
        return "greatest per cycle: " + rate

    def to_dict(self) -> dict:
        return {"problem": self.problem, "status": self.status, "converged": self.converged,
                "iterations": self.iterations, "wall_s": self.wall_s, "shear_per_s": self.shear_per_s,
                "loop_time_s": self.loop_time_s, "gain_ft": self.gain_ft,
                "energy_corrected_power": self.energy_corrected_power,
                "energy_corrected_power_hp": self.energy_corrected_power_hp, "method": self.method, "nodes": self.nodes,
                "active_constraints": self.active(), "bounds": {k: list(v) for k, v in self.bounds.items()},
                "config": self.config, "versions": self.versions}

    def to_dataset(self) -> xr.Dataset:
        """The trajectory on a ``time`` dimension, each variable with its units and long name."""
        t = np.asarray(self.trajectory["time_s"])
        data = {k: ("time", np.asarray(self.trajectory[k]), {"units": u, "long_name": n}) for k, (u, n) in VARIABLES.items()}
        ds = xr.Dataset(data, coords={"time": ("time", t, {"units": "s", "long_name": "time along the loop"})})
        ds.attrs.update({k: json.dumps(v) if isinstance(v, (dict, list)) else v for k, v in self.to_dict().items()})
        return ds


def check_out(out) -> Path:
    """``out`` as a Path, refused (``OutputError``) where it exists and is not an empty
    directory: an optimum gets a directory of its own."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise OutputError(f"--out {out}: exists and is not an empty directory; name a new one")
    return out


def write(result: OptimalResult, out, figure) -> list[Path]:
    """Write ``out``/optimum.zarr, optimum.json and figures/optimum.png and .pdf (drawn by
    ``figure(result, path_stem)``), all or nothing: into a new directory beside ``out``,
    renamed into place.  Refused (``OutputError``) for an unconverged result and for an
    ``out`` that exists and is not empty."""
    if not result.converged:
        raise OutputError(f"{out}: not written: the solve did not converge ({result.status})")
    out = check_out(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        result.to_dataset().to_zarr(tmp / OPTIMUM_ZARR, mode="w", consolidated=False)
        (tmp / OPTIMUM_JSON).write_text(json.dumps(result.to_dict(), indent=2) + "\n")
        (tmp / "figures").mkdir()
        figure(result, tmp / "figures" / OPTIMUM_FIGURE)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"{out}: writing the optimum failed ({e.strerror or e}); nothing was written") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / OPTIMUM_ZARR, out / OPTIMUM_JSON] + [out / "figures" / f"{OPTIMUM_FIGURE}.{e}" for e in ("png", "pdf")]
