"""Validation against reference data: readers, surge-front extraction, comparison metrics and overlay plots.

Readers
    :func:`read_csv_series` reads a CSV with a header line (first column time, the others one series each).
    :func:`read_spheric` reads the SPHERIC Test 2 whitespace-separated text file (header
    ``Time (s) P1 (Pa) ... P8 (Pa) H1 (m) ... H4 (m)``, see ``examples/data/kleefsman2005/SOURCE.md``); the
    caller may map file columns to sensor names, because the distributed file has H1 and H3 swapped.
    :func:`reference_path` finds the bundled reference data (``wisph.examples`` package data, never
    ``/work/shared``).

Surge front (:func:`surge_front`)
    The leading edge of the fluid on the floor of a dam break: among the fluid particles within ``band``
    (default 2 d0) of the floor, the largest coordinate along the flow axis of a particle that is *attached*
    to the fluid body, i.e. that has at least ``min_neighbours`` other fluid particles within 1.5 d0
    (so that a lone droplet ahead of the front does not count); plus d0/2, the half spacing a particle's
    volume reaches past its centre (the initial column then reads exactly its width L). The distance is
    measured from ``origin`` (the back wall). :class:`SurgeFrontObserver` records it at every sensor sample of a
    :class:`~wisph.simulation.Simulation`.

Metrics (:func:`compare`)
    Per sensor: the peak value and its time in the computed and in the reference series (inside an optional
    window), the peak's relative error and its time error, and the RMS of computed - reference over the window,
    with the computed series interpolated linearly onto the reference times (reference points outside the
    computed time range are left out). :func:`first_crossing` gives the time a series first rises through a
    threshold (used for impact onset).

MARIN first impact (:func:`marin_first_impact`)
    Runs ``marin_2d`` (with optional scene overrides) and returns the dimensionless time t* = t sqrt(g/H) at
    which probe P1's p* = p/(rho g H) first rises through a threshold, with the experiment's (Buchner 2002)
    time for the same threshold. :func:`at_spacing` gives the overrides of any bundled scene for another
    spacing d0: dt scaled with d0 (fixed CFL number) and alpha with dt squared, as the paper pairs them (0.005
    at 1 ms, 0.0013 at 0.5 ms), since the density term alpha (rho0 - rho)/dt^2 of (27) grows as 1/dt^2.

Plots (:func:`overlay_plot`): computed and reference series on one axis, written as PNG with matplotlib's Agg
backend.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import InputError


# ---------------------------------------------------------------------------------------------------- readers
@dataclass
class ReferenceSeries:
    """Reference data: one time axis and named series on it; ``units`` maps a name to its unit if known."""

    time: np.ndarray
    values: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    source: str = ""

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[name]

    @property
    def names(self) -> list[str]:
        return list(self.values)


def reference_path(dataset: str, filename: str) -> Path:
    """Path of a bundled reference file ``examples/data/<dataset>/<filename>`` (package ``wisph.examples``)."""
    from .scenes import examples_dir

    path = examples_dir() / "data" / dataset / filename
    if not path.is_file():
        raise InputError(f"reference data {dataset}/{filename} not found under {path.parent}")
    return path


_UNIT = re.compile(r"^\s*(.*?)\s*\(([^)]*)\)\s*$")


def _split_unit(label: str) -> tuple[str, str]:
    match = _UNIT.match(label)
    return (match.group(1), match.group(2)) if match else (label.strip(), "")


def read_csv_series(path, mapping: dict[str, str] | None = None) -> ReferenceSeries:
    """A CSV with a header line; the first column is time, every other column a series named by its header.

    Header labels may carry a unit in parentheses (``P1 (Pa)``). ``mapping`` renames columns (file label ->
    sensor name); columns it does not name keep their label.
    """
    path = Path(path)
    lines = [line for line in path.read_text().splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise InputError(f"{path}: empty reference file")
    header = [c.strip() for c in lines[0].split(",")]
    try:
        data = np.array([[float(v) for v in line.split(",")] for line in lines[1:]], float)
    except ValueError as error:
        raise InputError(f"{path}: not a numeric CSV after the header: {error}") from None
    if data.ndim != 2 or data.shape[1] != len(header):
        raise InputError(f"{path}: rows do not match the {len(header)} header columns")
    return _series(header, data, mapping, str(path))


def read_spheric(path, mapping: dict[str, str] | None = None) -> ReferenceSeries:
    """The SPHERIC Test 2 measurement file: whitespace-separated columns under a header line such as
    ``Time (s) P1 (Pa) P2 (Pa) ... H4 (m)``.

    ``mapping`` maps a file column label to the sensor name it really is, e.g. ``{"H1": "H3", "H3": "H1"}``
    for the distributed file, whose H1 and H3 columns are swapped relative to the figure's labels. Lines that do
    not parse as numbers after the header (comments, blank lines) are skipped.
    """
    path = Path(path)
    text = path.read_text().splitlines()
    header_index = next((i for i, line in enumerate(text) if line.strip() and not _numeric(line)), None)
    if header_index is None:
        raise InputError(f"{path}: no header line (expected 'Time (s) P1 (Pa) ...')")
    labels = re.findall(r"[^\s()]+(?:\s*\([^)]*\))?", text[header_index])
    rows = [line.split() for line in text[header_index + 1:] if line.strip() and _numeric(line)]
    if not rows:
        raise InputError(f"{path}: no data rows after the header")
    width = len(rows[0])
    if len(labels) != width:
        raise InputError(f"{path}: header has {len(labels)} columns ({', '.join(labels)}), rows have {width}")
    data = np.array([[float(v) for v in row] for row in rows if len(row) == width], float)
    return _series(labels, data, mapping, str(path))


def _numeric(line: str) -> bool:
    try:
        [float(v) for v in line.replace(",", " ").split()]
        return True
    except ValueError:
        return False


def _series(labels, data, mapping, source) -> ReferenceSeries:
    mapping = mapping or {}
    names_units = [_split_unit(label) for label in labels]
    known = {name for name, _ in names_units[1:]}
    for key in mapping:
        if key not in known:
            raise InputError(f"{source}: column mapping names {key!r}; the file has {', '.join(sorted(known))}")
    values, units = {}, {}
    for (name, unit), column in zip(names_units[1:], data[:, 1:].T):
        target = mapping.get(name, name)
        values[target] = column.copy()
        units[target] = unit
    return ReferenceSeries(data[:, 0].copy(), values, units, source)


# ------------------------------------------------------------------------------------------------ surge front
def surge_front(x: np.ndarray, fluid: np.ndarray, d0: float, floor: float = 0.0, origin: float = 0.0,
                axis: int = 0, band: float = 2.0, min_neighbours: int = 2) -> float:
    """Leading-edge distance of the fluid along ``axis`` from ``origin`` (see the module docstring).

    ``x``: particle positions (n, >= dimension); ``fluid``: mask of fluid particles; the vertical axis is the
    last of the dimension (y in 2D, z in 3D): pass positions with exactly ``dimension`` columns.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(x, float)[np.asarray(fluid, bool)]
    if len(pts) == 0:
        return math.nan
    vertical = pts.shape[1] - 1
    low = pts[pts[:, vertical] < floor + band * d0]
    if len(low) == 0:
        return math.nan
    tree = cKDTree(pts)
    order = np.argsort(-low[:, axis])
    for k in order:
        count = len(tree.query_ball_point(low[k], 1.5 * d0)) - 1
        if count >= min_neighbours:
            return float(low[k, axis] + 0.5 * d0 - origin)
    return float(low[order[0], axis] + 0.5 * d0 - origin)


class SurgeFrontObserver:
    """Simulation observer: the surge front at every sensor sample (``times``, ``fronts`` in m)."""

    def __init__(self, d0: float, dimension: int, floor: float = 0.0, origin: float = 0.0, axis: int = 0, **options):
        self.d0, self.dimension, self.floor, self.origin, self.axis = d0, dimension, floor, origin, axis
        self.options = options
        self.times: list[float] = []
        self.fronts: list[float] = []

    def __call__(self, simulation, sample) -> None:
        from .particles import FLUID

        x = simulation.particles.x.numpy()[:, : self.dimension]
        fluid = simulation.particles.kind.numpy() == FLUID
        self.times.append(simulation.time)
        self.fronts.append(surge_front(x, fluid, self.d0, self.floor, self.origin, self.axis, **self.options))


# ----------------------------------------------------------------------------------------------------- metrics
@dataclass
class Comparison:
    """Computed vs reference for one sensor (units those of the inputs)."""

    name: str
    peak: float
    peak_time: float
    reference_peak: float
    reference_peak_time: float
    peak_error: float  # peak / reference_peak - 1
    peak_time_error: float  # peak_time - reference_peak_time
    rms: float  # RMS of computed - reference over the window, at the reference times
    points: int  # reference points used for the RMS

    def line(self) -> str:
        return (f"{self.name}: peak {self.peak:.4g} at {self.peak_time:.4g} (reference {self.reference_peak:.4g} at "
                f"{self.reference_peak_time:.4g}; {100 * self.peak_error:+.1f} %, dt {self.peak_time_error:+.4g}), "
                f"RMS {self.rms:.4g} over {self.points} points")


def _window(t, window):
    t = np.asarray(t, float)
    if window is None:
        return np.ones(len(t), bool)
    lo, hi = window
    return (t >= (-math.inf if lo is None else lo)) & (t <= (math.inf if hi is None else hi))


def rms_error(time, values, ref_time, ref_values, window=None) -> tuple[float, int]:
    """RMS of computed - reference at the reference times inside ``window`` and the computed time range."""
    time, values = np.asarray(time, float), np.asarray(values, float)
    ref_time, ref_values = np.asarray(ref_time, float), np.asarray(ref_values, float)
    use = _window(ref_time, window) & (ref_time >= time.min()) & (ref_time <= time.max())
    if not use.any():
        return math.nan, 0
    computed = np.interp(ref_time[use], time, values)
    return float(np.sqrt(np.mean((computed - ref_values[use]) ** 2))), int(use.sum())


def compare(name: str, time, values, ref_time, ref_values, window=None) -> Comparison:
    """Peak value, peak time and RMS error of one computed series against its reference."""
    time, values = np.asarray(time, float), np.asarray(values, float)
    ref_time, ref_values = np.asarray(ref_time, float), np.asarray(ref_values, float)
    mine, theirs = _window(time, window), _window(ref_time, window)
    if not mine.any() or not theirs.any():
        raise ValueError(f"{name}: no samples inside the window {window}")
    i = int(np.nanargmax(np.where(mine, values, -np.inf)))
    j = int(np.nanargmax(np.where(theirs, ref_values, -np.inf)))
    rms, points = rms_error(time, values, ref_time, ref_values, window)
    peak_error = values[i] / ref_values[j] - 1.0 if ref_values[j] != 0 else math.nan
    return Comparison(name, float(values[i]), float(time[i]), float(ref_values[j]), float(ref_time[j]),
                      float(peak_error), float(time[i] - ref_time[j]), rms, points)


def first_crossing(time, values, threshold: float, after: float = -math.inf) -> float:
    """First time (linearly interpolated) after ``after`` at which ``values`` rises through ``threshold``."""
    time, values = np.asarray(time, float), np.asarray(values, float)
    for k in range(1, len(time)):
        if time[k] <= after:
            continue
        if values[k] >= threshold and values[k - 1] < threshold:
            s = (threshold - values[k - 1]) / (values[k] - values[k - 1])
            return float(time[k - 1] + s * (time[k] - time[k - 1]))
    return math.nan


MARIN = "buchner2002_marin_2d_dambreak_pressure"
GRAVITY = 9.81


@dataclass
class FirstImpact:
    """P1's first rise through ``threshold`` in t* = t sqrt(g/H), computed and measured."""

    computed: float
    reference: float
    t_star: np.ndarray
    p_star: np.ndarray
    measured: ReferenceSeries
    simulation: object

    @property
    def error(self) -> float:
        """Relative error of the computed onset time."""
        return self.computed / self.reference - 1.0


def at_spacing(scene_name: str, d0: float) -> dict:
    """Scene overrides for the bundled scene at spacing d0: dt scaled with d0 from the scene's, and the
    strategy's ``alpha`` (if it has one) with dt^2."""
    from .scenes import load_scene

    scene = load_scene(scene_name)
    dt0 = scene["time"]["dt"]
    dt = dt0 * d0 / scene.d0
    overrides = {"particles.spacing": d0, "time.dt": dt}
    alpha0 = scene["ppe"].get("parameters", {}).get("alpha")
    if alpha0 is not None:
        overrides["ppe.parameters.alpha"] = alpha0 * (dt / dt0) ** 2
    return overrides


def marin_first_impact(overrides: dict | None = None, device: str = "cpu", end_star: float = 3.0,
                       threshold: float = 0.1) -> FirstImpact:
    """Run ``marin_2d`` to t* = ``end_star`` and time P1's first impact against Buchner (2002)."""
    from .scenes import load_scene
    from .simulation import Simulation

    scene = load_scene("marin_2d", overrides=overrides)
    H = scene["fluid_blocks"][0]["hi"][1]
    scale = math.sqrt(GRAVITY / H)
    simulation = Simulation(scene, device=device)
    simulation.run(end_time=end_star / scale)
    t_star = np.array(simulation.series.time) * scale
    p_star = simulation.series.array("P1") / (scene.rho0 * GRAVITY * H)
    measured = read_csv_series(reference_path(MARIN, "exp_pressure_sensor_P1.csv"))
    return FirstImpact(first_crossing(t_star, p_star, threshold), first_crossing(measured.time, measured["P1"], threshold),
                       t_star, p_star, measured, simulation)


# ------------------------------------------------------------------------------------------------------- plots
def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display needed), imported on first use."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def overlay_plot(path, computed: dict, references: dict, xlabel: str = "t", ylabel: str = "", title: str = "",
                 xlim=None) -> Path:
    """Write a PNG overlaying computed series (lines) and reference series (markers).

    ``computed`` and ``references`` map a legend label to ``(time, values)``.
    """
    plt = pyplot()

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    for label, (t, v) in computed.items():
        ax.plot(t, v, "-", lw=1.6, label=label)
    markers = "osd^v<>"
    for k, (label, (t, v)) in enumerate(references.items()):
        ax.plot(t, v, markers[k % len(markers)], ms=5, mfc="none", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    if xlim is not None:
        ax.set_xlim(*xlim)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


__all__ = ["Comparison", "ReferenceSeries", "SurgeFrontObserver", "compare", "first_crossing", "overlay_plot",
           "read_csv_series", "read_spheric", "reference_path", "rms_error", "surge_front"]
