"""The IMS preset reproduces the recordings of the builds before: within rounding anywhere, bit for bit here.

Two fixed-seed runs, as

    rt-loop --driver sim --pace fast --duration 1 --seed 3 --controller off --record off.h5
    rt-loop --driver sim --pace fast --duration 2 --seed 3 --controller ppf+fxlms --record on.h5

write them (the whole ``/ticks``: the 30 columns every IMS recording has had, the run and its 26-tick stop
ramp; the spec sensors' 12 columns the ring carries since after them are the plant's frame copied, checked in
tests/rt/test_spec_sensor_columns.py, and are left out here so the digests of the builds before still hold).

**Within rounding, on any machine.** ``data/ims_reference.npz`` holds every 100th row and the
26 rows of the stop ramp of both runs as commit 990ed47 (the build before the faster-tick change,
itself bit-identical to 1ee4ad8, the build before the rig description drove the core) wrote them
on this project's machine (``python tools/compare_recordings.py --baseline TREE
--write-reference PATH`` writes such a file from any tree). Every column must agree with it to
1e-9 of that column's largest magnitude. Why that bound: the same build on the same machine
differs from itself by up to 1.2e-10 with OpenBLAS's Sandybridge or Prescott kernels instead of
its Haswell ones (``OPENBLAS_CORETYPE``: the FE model's degenerate mode pairs come out of LAPACK
rotated differently), so a CPU of another family may move a run that far; the faster tick's own
arithmetic (the FIRs summed in transposed form, the RK4 step as one matrix at a constant speed)
moves it by about 1e-14 (BENCHMARKS.md). Anything that changes the model, the filters, the
controllers or the noise moves it by orders of magnitude more.

**Bit for bit, in the environment the digests were taken in** (library versions, the CPU LLVM
compiles for and numba's CPU settings, the kernel set of every OpenBLAS loaded): SHA-256 of the whole rows of this build. Elsewhere that
part says why it does not apply instead of failing.
"""

import hashlib
import os
from pathlib import Path

import llvmlite.binding as llvm
import numba
import numpy as np
import pytest
import scipy
import scipy.linalg  # noqa: F401 - loads its OpenBLAS, which the environment names
from threadpoolctl import threadpool_info

from rt import loop
from rt.build import build
from hil.config import RigConfig

REFERENCE = Path(__file__).parent / "data" / "ims_reference.npz"
RUNS = {"off": 1.0, "ppf+fxlms": 2.0}
TOLERANCE = 1e-9  # of each column's largest magnitude (module docstring)
BASE_COLUMNS = 30  # the ring's columns before the spec sensors' (module docstring)
DIGESTS_TAKEN_IN = {"numpy": "2.4.6", "scipy": "1.17.1", "numba": "0.68.1", "cpu": "znver3", "numba_cpu": ("", ""),
                    "openblas": ("Haswell", "Haswell")}
DIGESTS = {
    "off": "ef6e693165a3f101cc027f29a5cfae06924e8591d98ceb1c21964278a14fae0c",
    "ppf+fxlms": "83f32f68e2e137b64b243aa5e8f582a3789594bc5af1487379b25d02a18d5e96",
}


def environment():
    openblas = tuple(sorted(i.get("architecture") or "" for i in threadpool_info() if i.get("internal_api") == "openblas"))
    return {"numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__,
            "cpu": llvm.get_host_cpu_name(), "numba_cpu": (os.environ.get("NUMBA_CPU_NAME", ""),
                                                           os.environ.get("NUMBA_CPU_FEATURES", "")),
            "openblas": openblas}


@pytest.fixture(scope="module", params=sorted(RUNS))
def run(request):
    controller = request.param
    duration_s = RUNS[controller]
    config = (RigConfig().replace("loop", pace="fast", duration_s=duration_s, ring_seconds=duration_s + 1.0)
              .replace("sim", seed=3).replace("controller", mode=controller))
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0
    ri = setup.layout.ring
    assert ri.sensors == BASE_COLUMNS and ri.width == BASE_COLUMNS + ri.n_sensors  # the spec sensors come last
    return controller, np.ascontiguousarray(rows[:, :BASE_COLUMNS]), setup.layout.ring_columns[:BASE_COLUMNS]


def test_a_fixed_seed_ims_run_reproduces_the_build_before_within_rounding(run):
    controller, rows, columns = run
    name = controller.replace("+", "_")
    with np.load(REFERENCE) as reference:
        assert tuple(reference["columns"]) == tuple(columns)
        assert rows.shape == tuple(reference[f"{name}_shape"])
        expected = reference[f"{name}_rows"]
        scale = reference[f"{name}_column_max"]
        ticks = reference[f"{name}_ticks"]
    actual = rows[ticks]
    bound = TOLERANCE * np.where(scale > 0, scale, 1.0)
    difference = np.abs(actual - expected)
    worst = int(np.argmax(np.max(difference / bound, axis=0)))
    assert np.all(difference <= bound), (
        f"{controller}: column {columns[worst]} differs by {np.max(difference[:, worst]):.3g}, "
        f"more than {TOLERANCE:g} of its largest magnitude {scale[worst]:.3g}")


def test_a_fixed_seed_ims_run_is_bit_identical_where_the_digests_were_taken(run):
    controller, rows, _ = run
    here = environment()
    if here != DIGESTS_TAKEN_IN:
        pytest.skip(f"digests taken with {DIGESTS_TAKEN_IN}, this is {here} (the rounding test above still holds)")
    assert hashlib.sha256(np.ascontiguousarray(rows).tobytes()).hexdigest() == DIGESTS[controller]
