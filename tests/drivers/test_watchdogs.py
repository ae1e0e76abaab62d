"""The two watchdogs of a link, derived from its block length and rate (hil.config.link_watchdogs), overridable,
and the faults that say by how much they were exceeded."""

import h5py
import numpy as np
import pytest

from drivers.canbus import formats
from dsp import safety
from hil.config import ConfigError, RigConfig
from rt import loop
from rt.build import build
from rt.cli import main
from hil.config import link_watchdogs
from hil.rig import model_rotor
from rt.links import can_setup
from tests.drivers.test_replay import record


@pytest.mark.parametrize("rate_hz, block, expected", [
    (10_000.0, 1, (10, 100.0)),  # the sim and shm: one sample a block
    (2_000.0, 5, (11, 100.0)),  # serial's default blocks at 2 kHz: two lost blocks (10 samples) are bridged
    (500.0, 50, (101, 2000.0)),  # a slow link: 20 block periods of 0.1 s
])
def test_the_rule_two_lost_blocks_and_one_sample_and_twenty_block_periods(rate_hz, block, expected):
    config = RigConfig().replace("loop", rate_hz=rate_hz).replace("driver", give_up_s=5.0)
    assert link_watchdogs(config, block) == expected


def test_a_give_up_time_within_the_link_watchdog_is_refused_naming_both():
    config = RigConfig().replace("loop", rate_hz=500.0)  # give_up_s 2 s, the derived watchdog 2000 ms
    with pytest.raises(ConfigError, match=r"\[driver\]\.give_up_s \(2 s\) must exceed the link watchdog \(2000 ms, "
                                          r"derived from the link\)"):
        link_watchdogs(config, 50)


def test_the_config_overrides_either_watchdog():
    config = RigConfig().replace("safety", watchdog_ticks=25).replace("driver", watchdog_ms=300.0)
    assert link_watchdogs(config, 5) == (25, 300.0)


def test_a_can_run_takes_its_watchdogs_from_its_frames():
    cfg = can_setup()
    samples = formats(cfg.driver.dbc, model_rotor(cfg).spec)[0].samples
    setup = build(cfg.replace("driver", watchdog_ms=0.0))  # can_setup sets 500 ms: back to the rule
    try:
        assert setup.sf.params.watchdog_ticks == max(10, 2 * samples + 1)
        assert setup.timing[loop.T_LINK_WATCHDOG_NS] == int(max(100.0, 20 * samples / cfg.loop.rate_hz * 1e3) * 1e6)
        assert setup.config.safety.watchdog_ticks == max(10, 2 * samples + 1)  # the run's config states them
    finally:
        setup.driver.close()


def test_the_stale_input_fault_says_how_many_samples_were_held_against_the_watchdog(tmp_path, capsys):
    """A replay of a recording with 12 rows cut out: more lost samples in a row than its watchdog's 10."""
    columns, ticks, _ = record(tmp_path / "sim.h5")
    with h5py.File(tmp_path / "sim.h5", "r") as source, h5py.File(tmp_path / "cut.h5", "w") as handle:
        for key in ("rate_hz", "config"):
            handle.attrs[key] = source.attrs[key]
        handle.create_dataset("ticks", data=np.r_[ticks[:1000], ticks[1012:]]).attrs["columns"] = columns
    assert main(["--driver", "replay", "--recording", str(tmp_path / "cut.h5"), "--replay-pace", "fast", "--quiet",
                 "--duration", "0.3"]) == 1
    out = capsys.readouterr().out
    assert ("FAULT at tick 1009 (0.1009 s): stale input (watchdog): 10 samples in a row lost (1 ms at 10000 Hz), "
            "the stale-input watchdog's limit of 10 ([safety].watchdog_ticks) reached") in out


def test_the_kernel_keeps_the_stale_count_and_the_watchdog_as_the_fault_details():
    params = safety.SafetyParams(watchdog_ticks=7)
    state = safety.make_state(params, 2)
    out = np.empty(2)
    for k in range(7):
        safety.safety_step(params.kernel_params(), state, np.full(2, 500.0), True, False, False, False, k, out)
    assert safety.fault_info(state)[:2] == (True, 6)
    assert safety.fault_detail(state) == (safety.FAULT_STALE_INPUT, 7.0, 7.0)
    safety.reset_fault(state)
    assert safety.fault_detail(state) is None
