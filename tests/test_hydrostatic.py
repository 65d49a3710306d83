"""The paper's hydrostatic pre-analysis (section 4.1) in 2D at d0 = 0.02 m, dt = 1 ms, 2 s of flow.

alpha is chosen as the paper does, by running the pre-analysis over a range of alpha and applying the rule of
:func:`wisph.studies.choose_alpha`. Gates: the bottom pressure, averaged over the last 30 % of
the run, within 2 % of rho g H = 4905 Pa, and the fluid volume (sum m/rho over fluid) drifting by under 1 %.
The divergence-free scheme's drift is measured on the same scene and must be larger (the paper's finding): it
grows steadily (-1.1 % at 2 s) while the stabilized one swings by about 0.1 % about -0.3 %, so the two are told
apart only after about 1.2 s, hence 2 s of flow.

The same runs also give the formulations side by side (the paper's ordering), so the six cases run once,
in two local processes, for both tests (one xdist group, so that they share one worker and one fixture).
"""

import pytest

from wisph.scenes import load_scene
from wisph.studies import calibration_row, choose_alpha, compare, comparison_table, evidence_table

ALPHAS = (0.005, 0.01, 0.02, 0.04)
pytestmark = pytest.mark.xdist_group("hydrostatic_2d_2s")


@pytest.fixture(scope="module")
def formulations():
    """Results of the 2 s runs by strategy spec: divergence_free, density_invariant and stabilized per alpha."""
    specs = ["divergence_free", "density_invariant"] + [f"stabilized:alpha={alpha}" for alpha in ALPHAS]
    results = compare(load_scene("hydrostatic_2d"), specs, device="cpu", end_time=2.0, workers=2)
    return dict(zip(specs, results))


def test_hydrostatic_2d_stabilized_against_divergence_free(formulations):
    rows = [calibration_row(formulations[f"stabilized:alpha={alpha}"], alpha) for alpha in ALPHAS]
    chosen = choose_alpha(rows)
    divergence_free = formulations["divergence_free"]
    print("\n" + evidence_table(rows, chosen))
    print(f"chosen alpha = {chosen.alpha}: bottom pressure {100 * chosen.pressure_error:+.2f} %, "
          f"volume drift {100 * chosen.volume_drift:+.3f} %")
    print(f"divergence_free: bottom pressure {100 * divergence_free['sensors']['bottom']['relative_error']:+.2f} %, "
          f"volume drift {100 * divergence_free['volume_drift']:+.3f} %")
    assert abs(chosen.pressure_error) < 0.02
    assert abs(chosen.volume_drift) < 0.01
    assert abs(divergence_free["volume_drift"]) > abs(chosen.volume_drift)


def test_compare_reproduces_the_papers_ordering(formulations):
    # The paper's findings: divergence_free loses more volume than stabilized; density_invariant has noisier
    # pressure than stabilized. Noise metric: wisph.studies.pressure_noise (std about a 5-sample moving
    # average over |mean|) of the bottom sensor.
    results = [formulations[spec] for spec in ("divergence_free", "density_invariant", "stabilized:alpha=0.005")]
    print("\n" + comparison_table(results))
    by_name = {r["strategy"].split(":")[0]: r for r in results}
    assert abs(by_name["divergence_free"]["volume_drift"]) > abs(by_name["stabilized"]["volume_drift"])
    assert by_name["density_invariant"]["pressure_noise"] > 2 * by_name["stabilized"]["pressure_noise"]
    # All three hold the still tank for the whole 2 s; density_invariant did not (a surface particle thrown out of
    # the tank at 1.56 s) while its target density was rho0 also where the surface truncates the kernel
    # (wisph.sources.density_invariant): its noise, 1.74 % against stabilized's 0.12 %, is the paper's finding
    assert all(r["blow_up"] is None for r in results)


@pytest.mark.slow
def test_density_invariant_holds_the_papers_still_tank():
    """hydrostatic_2d_fine (the paper's section 4.1 tank at d0 = 0.01 m) with density_invariant at dt = 5e-4 s for
    its 4 s: it stopped at 1.05 s while (22) restored rho0 under the surface (wisph.sources.density_invariant).
    About 10 minutes on one CPU core."""
    from wisph.simulation import Simulation

    summary = Simulation(load_scene("hydrostatic_2d_fine", {"time.dt": 5e-4}), strategy="density_invariant",
                         device="cpu").run()  # a blow-up raises
    sensors = summary["sensors"]
    # Means over the last 30 %. 1 % on the bottom and 2 % on the side wall: the pre-analysis' gate halved and the
    # force sensors' gate (measured -0.52 % and -0.16 %); the volume, which (22) exists to keep, within 0.5 %
    # (measured -0.08 %; stabilized drifts -0.1 to -0.3 % here).
    assert abs(sensors["bottom"]["relative_error"]) < 0.01
    assert abs(sensors["side.x"]["relative_error"]) < 0.02
    assert abs(summary["volume_drift"]) < 0.005
