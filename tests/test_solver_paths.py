"""The PPE loop's fast paths give the simple path's iterates (issue: fast path accuracy equals simple path).

On the CPU the device-flag loop (the loop that becomes one CUDA graph on the GPU) is compared with the simple
host-checked loop (flag read every 10 iterations, iterations past convergence masked on the device). The
kernels are the same and the CPU is deterministic, so the check is exact: same iteration counts, bit-identical
pressure and positions. On the GPU, benchmarks/harness.py makes the same comparison for the captured graph.
"""

import numpy as np
import warp as wp

from wisph.scenes import load_scene
from wisph.simulation import Simulation


def test_device_loop_equals_host_checked_loop():
    scene = load_scene("dambreak_2d", {"particles.spacing": 0.146 / 12})
    runs = [Simulation(scene, device="cpu") for _ in range(2)]
    runs[1].step.ppe.mode = "chunked"
    assert runs[0].step.ppe.mode == "device_loop"
    for _ in range(30):
        reports = [run.advance() for run in runs]
        assert reports[0].ppe.iterations == reports[1].ppe.iterations
        assert reports[0].ppe.converged and reports[1].ppe.converged
    state = [run.particles.to_numpy(["p", "x"]) for run in runs]
    assert np.abs(state[0]["p"]).max() > 100.0
    assert np.array_equal(state[0]["p"], state[1]["p"])
    assert np.array_equal(state[0]["x"], state[1]["x"])


def test_multigrid_preconditioner_same_pressure_fewer_iterations():
    # Same scene and steps with the Jacobi and the multigrid preconditioner: both solves stop at the same
    # relative residual (ppe.tolerance = 1e-6), so the pressures may differ by about that much relative to the
    # largest pressure; 1e-5 leaves room for the 30 steps' accumulated difference in the positions. The
    # multigrid count must be well under the Jacobi one (measured 85 -> 7 at d0 = L/25; the gate is a factor 3).
    scene = load_scene("dambreak_2d")
    runs = [Simulation(scene, device="cpu") for _ in range(2)]
    assert runs[0].step.ppe.multigrid is not None
    runs[1].step.ppe.multigrid = None
    iterations = np.zeros(2)
    for _ in range(30):
        reports = [run.advance() for run in runs]
        assert all(r.ppe.converged for r in reports)
        iterations += [r.ppe.iterations for r in reports]
    p = [run.particles.to_numpy(["p"])["p"] for run in runs]
    print(f"mean PPE iterations: multigrid {iterations[0] / 30:.1f}, Jacobi {iterations[1] / 30:.1f}")
    assert np.abs(p[0] - p[1]).max() <= 1e-5 * np.abs(p[1]).max()
    assert iterations[0] * 3 < iterations[1]


def _dense(apply, n, device):
    """The matrix of a linear map on float64 device vectors, column by column."""
    columns = []
    e, out = wp.zeros(n, dtype=wp.float64, device=device), wp.zeros(n, dtype=wp.float64, device=device)
    for j in range(n):
        unit = np.zeros(n)
        unit[j] = 1.0
        e.assign(unit)
        apply(e, out)
        columns.append(out.numpy().copy())
    return np.array(columns).T


def test_multigrid_preconditioner_is_symmetric_positive_definite():
    # CG needs M symmetric positive definite (wisph.multigrid gives the argument). Checked on the assembled PPE
    # of a 2D dam break after 10 steps, restricted to the unknown rows: M and K built column by column; M must
    # be symmetric to round-off (1e-12 relative) and K^1/2 M K^1/2 positive definite. Its condition number
    # bounds CG's convergence rate, and the defaults (omega = 0.9, over-correction c = 1.5, two grid cycles) must
    # give a smaller one than the textbook cycle (omega = 2/3, c = 1, one cycle) on the same matrix.
    scene = load_scene("dambreak_2d", {"particles.spacing": 0.146 / 6})
    run = Simulation(scene, device="cpu")
    for _ in range(10):
        run.advance()
    step = run.step
    step.neighbours.build(run.particles.x)
    step.prepare(run.dt)
    ppe, n = step.ppe, run.particles.n
    unknown = ppe.row_type.numpy() == 0
    assert 100 < unknown.sum() < 1500
    k = _dense(ppe.apply_matrix, n, run.device)[np.ix_(unknown, unknown)]
    lam_k, vec_k = np.linalg.eigh(0.5 * (k + k.T))
    root = vec_k @ np.diag(np.sqrt(lam_k)) @ vec_k.T

    def spectrum():
        m = _dense(ppe.apply_preconditioner, n, run.device)[np.ix_(unknown, unknown)]
        return np.abs(m - m.T).max() / np.abs(m).max(), np.linalg.eigvalsh(root @ m @ root)

    asymmetry, lam = spectrum()
    multigrid = ppe.multigrid
    multigrid.omega, multigrid.correction, multigrid.cycles = wp.float64(2.0 / 3.0), wp.float64(1.0), 1
    textbook = spectrum()[1]
    print(f"M asymmetry {asymmetry:.1e}; MK in [{lam.min():.3g}, {lam.max():.3g}], condition {lam.max() / lam.min():.2f} "
          f"(textbook cycle {textbook.max() / textbook.min():.2f})")
    assert asymmetry < 1e-12
    assert lam_k.min() > 0.0 and lam.min() > 0.0
    assert lam.max() / lam.min() < textbook.max() / textbook.min()


def test_a_step_whose_neighbour_list_lacked_slots_is_repeated():
    # The step reads nothing back before the PPE solve; a neighbour list that lacked slots is found after it
    # (NeighbourList.complete), grows, and the step runs again. With too few slots forced on one run, both runs
    # must end the step with the same neighbours and the same positions: the repeated step differs only in
    # the PPE's warm start, and both solves stop at 1e-6 relative, so positions agree to 1e-6 d0.
    scene = load_scene("dambreak_2d", {"particles.spacing": 0.146 / 12})
    runs = [Simulation(scene, device="cpu") for _ in range(2)]
    starved = runs[1].step.neighbours
    starved.capacity = 4
    starved._allocate()
    reports = [run.advance() for run in runs]
    assert all(report.ppe.converged for report in reports)
    assert starved.capacity > 4 and starved.max_neighbours == runs[0].step.neighbours.max_neighbours
    x = [run.particles.to_numpy(["x"])["x"] for run in runs]
    assert np.abs(x[0] - x[1]).max() < 1e-6 * scene.d0


def test_two_weighted_grid_cycles_stay_positive_semi_definite_past_two():
    # Two plain grid cycles solve K_1 y = r_1 with (1 - (1 - t)^2) / t on an eigenvalue t of V K_1, negative past
    # t = 2; measured t reaches 2.03 on kleefsman_3d at d0 = 0.01 m (wisph.multigrid). The weighted cycles must
    # keep 1 - (1 - tau_1 t)(1 - tau_2 t) >= 0 up to low + high = 2.8, and stay a better solve than one cycle
    # (a smaller error factor) over the measured spectrum [0.3, 2.03].
    from wisph.multigrid import cycle_weights

    tau = cycle_weights(2, 0.3, 2.5)
    t = np.linspace(0.0, 2.8, 2801)
    error = (1.0 - tau[0] * t) * (1.0 - tau[1] * t)
    assert error.max() <= 1.0 + 1e-12
    measured = (t >= 0.3) & (t <= 2.03)
    assert np.abs(error[measured]).max() < np.abs(1.0 - t[measured]).max()
    assert cycle_weights(1, 0.3, 2.5) == [1.0]


def test_coarsest_solve_matrix_is_the_chebyshev_steps():
    # Each grid cycle solves the coarsest grid with one matrix S, built once per step by running the Chebyshev
    # steps on every unit residual (wisph.multigrid). S must equal coarsest_sweeps Chebyshev steps on D^-1 K
    # from zero (Saad, algorithm 12.1) computed here in numpy from the stored stencil, and applying S to a
    # residual must give S r. The stored coarsest matrix must be symmetric (a Galerkin product), which also
    # checks the slot-major stencil layout. Tolerance 1e-10 relative: the same float64 operations summed in
    # another order, over 16 steps.
    from wisph.multigrid import _coarsest_solve, chebyshev_coefficients

    run = Simulation(load_scene("hydrostatic_3d"), device="cpu")
    run.advance()
    multigrid = run.step.ppe.multigrid
    level = multigrid.levels[-1]
    dims = [level.dims[axis] for axis in range(3)]
    assert [level.reach[axis] for axis in range(3)] == [1, 1, 1] and len(multigrid.levels) > 1
    cells = multigrid.cells(level)
    off = level.off.numpy().reshape(27, cells)
    k = np.diag(level.diag.numpy())
    coords = np.stack(np.unravel_index(np.arange(cells), dims), axis=1)
    for s in range(27):
        neighbour = coords + np.array([s // 9 - 1, (s // 3) % 3 - 1, s % 3 - 1])
        inside = np.all((neighbour >= 0) & (neighbour < np.array(dims)), axis=1)
        k[np.arange(cells)[inside], np.ravel_multi_index(neighbour[inside].T, dims)] += off[s, inside]
        assert (off[s, ~inside] == 0.0).all()  # no coupling stored past the grid's edge
    occupied = level.diag.numpy() > 0
    assert 10 < occupied.sum() <= cells
    assert np.abs(k - k.T).max() <= 1e-12 * np.abs(k).max()
    inv = level.inv_diag.numpy()[:, None]
    steps = chebyshev_coefficients(multigrid.coarsest_sweeps, 0.02)
    identity = np.eye(cells)
    x = d = steps[0][1] * inv * identity
    for keep, scale in steps[1:]:
        d = keep * d + scale * inv * (identity - k @ x)
        x = x + d
    solve = multigrid._solve.numpy().reshape(cells, cells)
    assert np.abs(solve - x).max() <= 1e-10 * np.abs(x).max()
    r = np.random.default_rng(0).standard_normal(cells) * occupied
    level.r.assign(r)
    wp.launch(_coarsest_solve, dim=[cells, 1], inputs=[multigrid._solve, level], block_dim=1, device=run.device)
    assert np.allclose(level.y.numpy(), x @ r, rtol=1e-10, atol=1e-10 * np.abs(x @ r).max())
