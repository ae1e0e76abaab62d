"""The full fused tick (4 actuators self-sensing + PPF bank + FxLMS 2x2 + safety + plant) in --pace fast.

Per-tick percentiles come from the loop's own histogram (``rt-loop --pace fast
--controller ppf+fxlms --summary-json``); this benchmark gives the mean cost
per tick over a 1 s run, measured like the kernels in test_bench_dsp.py.
"""

from rt import loop
from rt.build import build
from hil.config import RigConfig

TICKS = 10_000


def test_full_tick(benchmark):
    config = (RigConfig().replace("loop", duration_s=TICKS / 10_000.0, pace="fast")
              .replace("controller", mode="ppf+fxlms"))
    warm = build(config)
    loop.run_loop(*warm.kernel_args())

    def fresh_setup():  # a run consumes its state, so each round gets a new one, built outside the timing
        return (build(config),), {}

    def run(setup):
        loop.run_loop(*setup.kernel_args())

    benchmark.extra_info.update(kernel="full_tick_sim", kind="compiled", samples=TICKS, channels=1)
    benchmark.pedantic(run, setup=fresh_setup, rounds=5, iterations=1)
