"""diag.recording's compensation: the chain filter's response, evaluated per window as the taps' DTFT, against
scipy's freqz (hil.rig.chain_response)."""

import numpy as np
import pytest

from diag.recording import compensation
from hil.config import RigConfig
from hil.rig import chain_response, model_rotor


@pytest.mark.parametrize("sensors", ["virtual", "true"])
def test_compensation_is_the_chain_filter_and_the_held_amplified_command(sensors):
    config = RigConfig()
    rotor = model_rotor(config)
    response = compensation(config, sensors, rotor)
    n = len(rotor.actuator_names)
    for freq_hz in (33.3, 133.33, 150.0, 200.0):  # 2000 to 12000 rpm
        got = response(freq_hz)
        # the chain's band-pass through scipy's freqz (hil.rig.chain_response), one value per displacement
        displacement = chain_response(config, [freq_hz])[0] if sensors == "virtual" else 1.0
        np.testing.assert_allclose(got[:n], displacement, rtol=1e-12, atol=0)
        # the commands' half: unchanged by the speed-up, and the chain's filter is not in it
        assert np.all(np.abs(got[n:]) <= 1.0) and not np.allclose(got[n:], got[:n])
