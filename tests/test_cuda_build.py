"""The CUDA code of every wisph kernel module compiles for the H100 (sm_90) on a machine without a GPU.

CI has no GPU, so the rest of the suite never builds the CUDA side, and a kernel that builds and runs on the
CPU can still fail to compile there (a tile operation, a block-level construct). Warp's bundled NVRTC compiles
ahead of time without a device (``wp.compile_aot_module``). Whether the kernels give the CPU's results on a GPU
is the harness's check (benchmarks/harness.py compares the fast and the simple PPE paths on the device).
"""

import importlib

import pytest
import warp as wp

# wisph.particles is left out: its only kernels come from a per-dtype factory, built when first used.
MODULES = ["wisph.boundaries", "wisph.multigrid", "wisph.neighbours", "wisph.operators",
           "wisph.ppe", "wisph.projection", "wisph.sensors", "wisph.simulation", "wisph.sources.density_invariant",
           "wisph.sources.divergence_free", "wisph.sources.stabilized"]


@pytest.mark.parametrize("name", MODULES)
def test_kernel_module_compiles_for_sm90(name, tmp_path):
    artifacts = wp.compile_aot_module(importlib.import_module(name), arch=90, module_dir=tmp_path)
    assert artifacts and all(path.stat().st_size > 0 for path in artifacts)
