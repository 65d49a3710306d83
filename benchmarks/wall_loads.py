"""Wall loads and still water on the GPU: the cases behind RESULTS "still tank" and "MARIN P1/P2".

Each case is a bundled scene with overrides and a strategy, run in this one process one after another (kernels
compile once); for each it writes NAME.csv (time and every series) and a line of summary.json (particles,
steps, ms/step, PPE iterations, sensors against their expected values, volume drift, blow-up diagnosis).

    python benchmarks/wall_loads.py --device cuda --groups still marin --out $OUT

Groups: ``still``: hydrostatic_2d_fine (the paper's section 4.1 tank at d0 = 0.01 m) to 4 s with
divergence_free at dt = 5e-4 and 1e-3 s, stabilized at dt = 1e-3 s over the paper's Fig. 4 alphas and
density_invariant at dt = 5e-4 s; ``marin``: marin_2d at d0 = 0.01 m (dt and alpha scaled the documented way,
wisph.validation.at_spacing) with each free-surface method, and divergence_free with the default one;
``marin-fine``: marin_2d at d0 = 0.005 and 0.0025 m with the scene's choices, and besides P1 and P2 a profile of
pressure sensors up the downstream wall (y = 0.0102 m is the floor-level probe of De Courcy et al. 2024's
incompressible delta-SPH reference) and the wall's force, to see where on the wall the load goes.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

from wisph import validation as V
from wisph.scenes import load_scene
from wisph.simulation import BlowUp, Simulation, default_device

STILL = [("still-df-dt5e-4", "divergence_free", {"time.dt": 5e-4}),
         ("still-df-dt1e-3", "divergence_free", {})]
STILL += [(f"still-st{alpha:g}", f"stabilized:alpha={alpha}", {}) for alpha in (0.0013, 0.0025, 0.005, 0.01, 0.025)]
STILL += [("still-di-dt5e-4", "density_invariant", {"time.dt": 5e-4})]


def marin_cases():
    overrides = V.at_spacing("marin_2d", 0.01)
    cases = [(f"marin-{method}", None, {**overrides, "free_surface.method": method, "free_surface.parameters": {}})
             for method in ("density", "divergence", "geometric")]
    return cases + [("marin-df-density", "divergence_free", dict(overrides))]


WALL_PROFILE = (0.0102, 0.05, 0.1, 0.25, 0.35)  # m, up the downstream wall x = 3.22 m, besides P1 and P2


def marin_fine_cases():
    scene = load_scene("marin_2d")
    sensors = [{k: v for k, v in spec.items() if v is not None} for spec in scene["sensors"]]
    sensors += [{"name": f"W{y * 1000:g}mm", "kind": "pressure", "position": [3.22, y]} for y in WALL_PROFILE]
    sensors.append({"name": "wall", "kind": "force", "lo": [3.22, 0.0], "hi": [3.22, 1.8]})
    return [(f"marin-{d0:g}", None, {**V.at_spacing("marin_2d", d0), "sensors": sensors}) for d0 in (0.005, 0.0025)]


def run_case(name, scene_name, strategy, overrides, device, out: Path) -> dict:
    scene = load_scene(scene_name, overrides)
    simulation = Simulation(scene, strategy=strategy, device=device)
    start = time.perf_counter()
    blow_up = None
    try:
        summary = simulation.run()
    except BlowUp as error:
        summary, blow_up = simulation.summary(), error.diagnosis
    wall = time.perf_counter() - start
    series = simulation.series
    with open(out / f"{name}.csv", "w", newline="") as f:
        writer = csv.writer(f)
        keys = list(series.values)
        writer.writerow(["time"] + keys)
        for k, t in enumerate(series.time):
            writer.writerow([f"{t:.6g}"] + [f"{series.values[key][k]:.8g}" for key in keys])
    return {"case": name, "scene": scene_name, "strategy": simulation.strategy.spec, "overrides": overrides,
            "free_surface": scene.free_surface().spec, "fluid": simulation.n_fluid, "wall": simulation.n_wall,
            "device": str(simulation.device), "wall_time_s": wall, "blow_up": blow_up, **summary}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=default_device())
    parser.add_argument("--groups", nargs="+", default=["still", "marin"], choices=["still", "marin", "marin-fine"])
    parser.add_argument("--out", default="runs/wall_loads")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = []
    if "still" in args.groups:
        cases += [(name, "hydrostatic_2d_fine", strategy, overrides) for name, strategy, overrides in STILL]
    if "marin" in args.groups:
        cases += [(name, "marin_2d", strategy, overrides) for name, strategy, overrides in marin_cases()]
    if "marin-fine" in args.groups:
        cases += [(name, "marin_2d", strategy, overrides) for name, strategy, overrides in marin_fine_cases()]
    rows = []
    for name, scene_name, strategy, overrides in cases:
        row = run_case(name, scene_name, strategy, overrides, args.device, out)
        rows.append(row)
        (out / "summary.json").write_text(json.dumps(rows, indent=1))
        sensors = {k: round(v.get("relative_error", v["mean"]), 4) for k, v in row["sensors"].items()}
        print(f"{name}: {row['steps']} steps {row['wall_time_s']:.1f} s {row['ms_per_step']:.2f} ms/step "
              f"drift {row['volume_drift']:+.4%} {sensors} {'BLEW UP ' + row['blow_up'] if row['blow_up'] else ''}",
              flush=True)


if __name__ == "__main__":
    main()
