"""The registry of PPE source terms: declarations, parsing, errors, the alpha = 0 limit of (27), and the fields a
strategy needs (a plugin's own among them)."""

import numpy as np
import pytest
import warp as wp
from lattice import pressures_after

from wisph import fields, sources
from wisph.errors import InputError
from wisph.scenes import load_scene
from wisph.simulation import Simulation


def test_builtins_registered_with_declarations():
    names = sources.available()
    assert {"divergence_free", "density_invariant", "stabilized"} <= set(names)
    alpha = names["stabilized"].cls.parameters[0]
    assert (alpha.name, alpha.kind, alpha.default, alpha.low, alpha.high) == ("alpha", "float", 0.005, 0.0, 1.0)
    assert names["density_invariant"].cls.needs == {"rho_star", "rho_target"}
    assert names["divergence_free"].cls.needs == {"div_u_star"}


def test_spec_parsing():
    strategy = sources.create("stabilized:alpha=0.005")
    assert strategy.alpha == 0.005 and strategy.spec == "stabilized:alpha=0.005"
    assert sources.create("stabilized").alpha == 0.005


def test_spec_rebuilds_a_string_parameter():
    class Measured(sources.SourceTerm):
        name, summary = "measured", "a strategy with a string parameter"
        parameters = (sources.Parameter("measure", "str", "mean", "which", choices=("max", "mean")),)

    strategy = Measured(measure="max")
    assert strategy.spec == "measured:measure='max'"
    rebuilt = sources.from_spec({"measured": Measured}, strategy.spec, "strategy", "measured:measure=max")
    assert rebuilt.measure == "max" and rebuilt.spec == strategy.spec
    assert sources.from_spec({"measured": Measured}, "measured:measure=max", "strategy", "").measure == "max"


@pytest.mark.parametrize("spec, fragment", [
    ("nonsense", "unknown strategy 'nonsense'; available: density_invariant, divergence_free, stabilized"),
    ("stabilized:beta=1", "unknown parameter 'beta'; allowed: alpha (float in [0, 1])"),
    ("stabilized:alpha=1.5", "alpha=1.5 is outside the allowed range; allowed: float in [0, 1]"),
    ("stabilized:alpha=-0.1", "allowed: float in [0, 1]"),
    ("stabilized:alpha=abc", "'abc' is not a float; allowed: float in [0, 1]"),
    ("stabilized:alpha", "is not key=value"),
    ("divergence_free:alpha=0.1", "unknown parameter 'alpha'; allowed: none"),
])
def test_bad_specs_one_line(spec, fragment):
    with pytest.raises(InputError) as error:
        sources.create(spec)
    message = str(error.value)
    assert fragment in message and "\n" not in message


def test_parameter_declaration_validated():
    with pytest.raises(InputError):
        sources.Parameter("gain", "float", 2.0, "a gain", low=0.0, high=1.0)
    with pytest.raises(ValueError):
        sources.Parameter("gain", "complex", 1.0, "a gain")


def test_stabilized_alpha_zero_equals_divergence_free():
    # Same scene, same device, same initial state: (27) with alpha = 0 is (17) term for term, so every step
    # (and its pressure) must agree to round-off. Tolerance 1e-6 relative, the solver's own.
    scene = load_scene("hydrostatic_2d")
    p = pressures_after(scene, ("stabilized:alpha=0", "divergence_free"), steps=25)
    assert np.abs(p[0]).max() > 1000.0
    assert np.abs(p[0] - p[1]).max() <= 1e-6 * np.abs(p[1]).max()


@wp.kernel
def _ratio(rho: wp.array(dtype=wp.float32), rho0: float, out: wp.array(dtype=wp.float32)):
    i = wp.tid()
    out[i] = rho[i] / rho0


def _rho_over_rho0(context: fields.FieldContext) -> None:
    wp.launch(_ratio, dim=context.particles.n, inputs=[context.particles.rho, context.rho0, context.out],
              device=context.particles.device)


@pytest.fixture
def ratio_field():
    """A field as a plugin adds one: rho/rho0, registered for the test only."""
    declared = fields.register_field("rho_over_rho0", "rho^n / rho0", "1", wp.float32, _rho_over_rho0)
    yield declared
    del fields.FIELDS[declared.name]


def test_a_registered_field_reaches_the_strategy_that_needs_it(ratio_field):
    class RatioProbe(sources.SourceTerm):
        name, summary = "ratio_probe", "divergence_free, keeping what it was given of rho/rho0"
        needs = frozenset({"rho_over_rho0", "div_u_star"})

        def __init__(self, **values):
            super().__init__(**values)
            self.seen = []

        def source(self, given, b):
            self.seen.append((given.rho_over_rho0.numpy().copy(), given["rho"].numpy().copy(), given.rho0))
            sources.create("divergence_free").source(given, b)

    probe = RatioProbe()
    run = Simulation(load_scene("hydrostatic_2d", {"particles.spacing": 0.05}), strategy=probe, device="cpu")
    for _ in range(3):
        run.advance()
    assert "rho_over_rho0" in run.particles.names and len(probe.seen) >= 3
    for ratio, rho, rho0 in probe.seen:
        assert rho.min() < rho0 < rho.max()  # the density varies: the field is not a constant
        np.testing.assert_allclose(ratio, rho / np.float32(rho0), rtol=1e-6)


def test_a_strategy_needing_an_unknown_field_is_refused():
    class Unknown(sources.SourceTerm):
        name, summary, needs = "needs_unknown", "needs a field nobody registered", frozenset({"no_such_field"})

    with pytest.raises(TypeError, match=r"strategy 'needs_unknown' needs unknown fields \['no_such_field'\]; "
                                        r"available: \[.*'div_u_star'.*'rho_star'"):
        sources.register(Unknown)
    assert "needs_unknown" not in sources.available()


def test_density_terms_leave_the_surface_truncation_alone():
    # Water at rest on the lattice: one row under the free surface the summation density is short by the
    # kernel's truncation (0.7 % at a 3h cutoff), which is no compression. rho_target is rho^n within the cutoff
    # of a free-surface particle and rho0 deeper, so density_invariant's (22) asks nothing of that row; with rho0
    # as its target the row's source was (rho0 - rho^n)/dt^2, larger than anything else in the tank, and the
    # still tank at d0 = 0.01 m blew up by 1.05 s. Tolerances: exact for the field (a copy of rho^n or rho0);
    # the source one row down within 2 % of that old value (what is left is the predictor's g dt^2 moving the
    # rows towards the floor).
    scene = load_scene("hydrostatic_2d")
    run = Simulation(scene, strategy="density_invariant", device="cpu")
    run.step.prepare(run.dt)
    state = run.particles.to_numpy(["x", "kind", "free_surface", "rho", "rho_target"])
    x, fluid = state["x"], state["kind"] == 0
    rho0, d0, reach = scene["fluid"]["density"], scene.d0, run.step.kernel.radius
    top = x[fluid, 1].max()
    inner = fluid & (np.abs(x[:, 0] - 0.25) < 0.1)  # away from the side walls
    near = inner & (x[:, 1] > top - reach + 0.5 * d0)  # the rows with a surface particle within the cutoff
    deep = inner & (x[:, 1] < top - reach - 0.5 * d0) & (x[:, 1] > reach + d0)
    second = inner & (np.abs(x[:, 1] - (top - d0)) < 0.25 * d0)
    assert near.sum() > 10 and deep.sum() > 10 and second.sum() > 3
    np.testing.assert_array_equal(state["rho_target"][near], state["rho"][near])
    np.testing.assert_array_equal(state["rho_target"][deep], np.float32(rho0))
    truncation = (rho0 - state["rho"][second]) / run.dt**2
    assert truncation.min() > 0.005 * rho0 / run.dt**2  # the row is short by the truncation
    P = run.particles
    given = sources.SourceFields(P.n, P.device, run.dt, rho0, 0, P.kind, P.free_surface, rho_star=P.rho_star,
                                 rho_target=P.rho_target)
    b = wp.zeros(P.n, dtype=wp.float64, device=P.device)
    sources.create("density_invariant").source(given, b)
    b = b.numpy()[np.argsort(P.ids.numpy())]
    assert np.abs(b[second]).max() < 0.02 * truncation.min()
