"""kleefsman_3d by spacing: each spacing's sensor series against the finest spacing's, and that difference
against the wall time per simulated second (the accuracy axis when no measurement is given).

Reads a folder holding ``runs.log`` (a JSON line per run, the ``timing.json`` of ``benchmarks/harness.py --full``
or the same keys gathered from a resumed ``wisph run``; other lines are notes) and ``d0_<d0>.csv`` (each run's sensors.csv).
Scoring is :mod:`wisph.reference`'s, as ``wisph resolution`` does it against its finest spacing: the relative
RMS difference of each sensor after a moving average of ``--average`` s on both series; a spacing's error is the
largest over the sensors. Prints the table (Markdown) and draws the chart. The recorded one (RESULTS.md):

    python benchmarks/kleefsman_3d_convergence.py benchmarks/data/kleefsman_3d_resolution \\
        --out benchmarks/kleefsman_3d_error_cost.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from wisph.reference import Scoring, run_reference, score
from wisph.scenes import load_scene
from wisph.validation import pyplot, read_csv_series

SHOWN = ("P1", "P3", "P4", "P5", "P7", "H4")  # the box's front face low to high, its top face, the height behind


def runs(folder: Path) -> list[dict]:
    """The folder's runs, coarsest first: d0, wall time per simulated second, particles, ms/step, series."""
    out = []
    for line in (folder / "runs.log").read_text().splitlines():
        if not line.startswith("{"):
            continue
        run = json.loads(line)
        d0 = float(run["overrides"].get("particles.spacing", load_scene(run["scene"]).d0))
        series = read_csv_series(folder / f"d0_{d0:g}.csv")
        out.append({"d0": d0, "wall_per_simulated_second": run["wall_time_s"] / run["end_time"],
                    "particles": run["particles"], "ms_per_step": run["ms_per_step_median"],
                    "series": {"time": series.time, **{name: series[name] for name in series.names}}})
    return sorted(out, key=lambda r: -r["d0"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--out", required=True, help="the chart (PNG)")
    parser.add_argument("--average", type=float, default=0.005, help="moving average on both series (s)")
    args = parser.parse_args()
    scene = load_scene("kleefsman_3d")
    results = runs(args.folder)
    finest = results[-1]
    reference = run_reference(finest["series"], scene, Scoring(average=args.average), f"d0 = {finest['d0']:g} m")
    print("| d0 (m) | particles | ms/step | wall s / simulated s | " + " | ".join(SHOWN) + " | largest (sensor) |")
    print("| " + " | ".join(["---"] * (5 + len(SHOWN))) + " |")
    for r in results[:-1]:
        scores = score(reference, r["series"])
        r["error"] = scores.error
        largest = max(scores.sensors.values(), key=lambda s: s.relative_rms if np.isfinite(s.relative_rms) else -1)
        r["relative_rms"] = {name: scores.sensors[name].relative_rms for name in SHOWN}
        print(f"| {r['d0']:g} | {r['particles']} | {r['ms_per_step']:.2f} | {r['wall_per_simulated_second']:.1f} | "
              + " | ".join(f"{r['relative_rms'][name]:.3f}" for name in SHOWN)
              + f" | {scores.error:.3f} ({largest.name}) |")
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(6.5, 4.5))
    scored = results[:-1]
    cost = [r["wall_per_simulated_second"] for r in scored]
    axis.plot(cost, [100 * r["error"] for r in scored], "o-", color="k", lw=1.5,
              label="stabilized: largest over the sensors")
    for colour, name in enumerate(SHOWN):
        axis.plot(cost, [100 * r["relative_rms"][name] for r in scored], ".--", lw=0.8, color=f"C{colour}", label=name)
    for r in scored:
        axis.annotate(f"{r['d0']:g}", (r["wall_per_simulated_second"], 100 * r["error"]), xytext=(4, 4),
                      textcoords="offset points", fontsize=7)
    axis.set_xscale("log")
    axis.set_yscale("log")
    axis.set_xlabel("wall time per simulated second (s, H100)")
    axis.set_ylabel(f"relative RMS against d0 = {finest['d0']:g} m (%)")
    axis.set_title("kleefsman_3d: difference from the finest spacing against cost, a point per d0 (m)", fontsize=9)
    axis.grid(alpha=0.3, which="both")
    axis.legend(fontsize=7, loc="lower left", ncol=3)
    figure.tight_layout()
    figure.savefig(args.out, dpi=100)


if __name__ == "__main__":
    main()
