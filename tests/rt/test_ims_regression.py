"""The IMS preset reproduces, bit for bit, the recordings of the build before the rig description drove the core.

The digests are SHA-256 of the whole ``/ticks`` dataset (float64, C order) of

    rt-loop --driver sim --pace fast --duration 1 --seed 3 --controller off --record off.h5
    rt-loop --driver sim --pace fast --duration 2 --seed 3 --controller ppf+fxlms --record on.h5

as commit 1ee4ad8 (the last before the change) wrote them on this project's machine (x86-64, numpy 2.4.6,
scipy 1.17.1, numba 0.68.1). Other library versions may round differently (the FE model's eigenvectors come
from LAPACK): there the digests say nothing, and the test says so instead of failing.
"""

import hashlib

import numpy as np
import numba
import pytest
import scipy

from rt import loop
from rt.build import build
from hil.config import RigConfig

RECORDED_WITH = {"numpy": "2.4.6", "scipy": "1.17.1", "numba": "0.68.1"}
DIGESTS = {
    ("off", 1.0): "2c291b28b526d3c4c1fd52a25d5b5de5132f1552bd1152a94e4884837797ef94",
    ("ppf+fxlms", 2.0): "baf84879a31f01159234d90c5dceaa7fab0693c66f62e76515a827ce424df39e",
}


@pytest.mark.parametrize("controller, duration_s", sorted(DIGESTS))
def test_a_fixed_seed_ims_run_is_bit_identical_to_the_build_before(controller, duration_s):
    versions = {"numpy": np.__version__, "scipy": scipy.__version__, "numba": numba.__version__}
    if versions != RECORDED_WITH:
        pytest.skip(f"digests recorded with {RECORDED_WITH}, this is {versions}")
    config = (RigConfig().replace("loop", pace="fast", duration_s=duration_s, ring_seconds=duration_s + 1.0)
              .replace("sim", seed=3).replace("controller", mode=controller))
    setup = build(config)
    loop.run_loop(*setup.kernel_args())
    rows, lost = setup.ring.reader().read()
    assert lost == 0 and rows.shape == (int(duration_s * 10_000) + 26, 30)  # the run, then the 26-tick stop ramp
    assert hashlib.sha256(np.ascontiguousarray(rows).tobytes()).hexdigest() == DIGESTS[(controller, duration_s)]
