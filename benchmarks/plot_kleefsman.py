"""Sensor series of kleefsman_3d runs on one figure: pressures P1, P3, P5, P7 (kPa) and heights H1-H4 (m).

Each run is LABEL=CSV (a run's sensors.csv, as ``wisph run`` and ``benchmarks/harness.py --full`` write it); the
runs are drawn solid, dashed, dotted, dash-dotted and dash-dot-dotted in turn. The recorded figures
(benchmarks/RESULTS.md):

    python benchmarks/plot_kleefsman.py --out benchmarks/kleefsman_3d_sensors.png \\
        "d0 = 0.01 m, H100=benchmarks/data/kleefsman_3d_fine_6s/stabilized.csv" \\
        "d0 = 0.04 m, CPU=benchmarks/data/kleefsman_3d_d0.04_cpu/sensors.csv"
    python benchmarks/plot_kleefsman.py --out benchmarks/kleefsman_3d_resolution.png \\
        --title "kleefsman_3d by spacing d0, stabilized, cutoff 2h, H100" \\
        "d0 = 0.01 m=benchmarks/data/kleefsman_3d_resolution/d0_0.01.csv" \\
        "d0 = 0.02 m=benchmarks/data/kleefsman_3d_resolution/d0_0.02.csv" \\
        "d0 = 0.015 m=benchmarks/data/kleefsman_3d_resolution/d0_0.015.csv" \\
        "d0 = 0.0075 m=benchmarks/data/kleefsman_3d_resolution/d0_0.0075.csv" \\
        "d0 = 0.005 m (to 5.22 s)=benchmarks/data/kleefsman_3d_resolution/d0_0.005.csv"
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from wisph.validation import read_csv_series  # noqa: E402

PANELS = [(("P1", "P3", "P5", "P7"), 1e-3, "p (kPa)"), (("H1", "H2", "H3", "H4"), 1.0, "water height (m)")]
STYLES = ["-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1))]  # one per run, in turn


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="LABEL=CSV")
    parser.add_argument("--out", required=True)
    parser.add_argument("--title", default="kleefsman_3d (SPHERIC Test 2), cutoff 2h")
    parser.add_argument("--arrival", type=float, default=0.42, help="the paper's time of the water reaching the box (s)")
    args = parser.parse_args()
    runs = [(label, read_csv_series(path)) for label, path in (item.rsplit("=", 1) for item in args.runs)]
    figure, axes = plt.subplots(len(PANELS), 1, figsize=(9, 7), sharex=True)
    for axis, (names, scale, ylabel) in zip(axes, PANELS):
        for index, (label, series) in enumerate(runs):
            for colour, name in enumerate(names):
                axis.plot(series.time, series[name] * scale, color=f"C{colour}", lw=1.0 if index == 0 else 0.8,
                          ls=STYLES[index % len(STYLES)], label=f"{name}, {label}")
        axis.set_ylabel(ylabel)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7, ncol=len(runs))
    axes[0].axvline(args.arrival, color="k", ls=":", lw=1)
    axes[-1].set_xlabel("t (s)")
    figure.suptitle(args.title)
    figure.tight_layout()
    figure.savefig(args.out, dpi=100)


if __name__ == "__main__":
    main()
