"""On the real rig: AUSCULT_HARDWARE=1 AUSCULT_NETFT_HOST=192.168.1.1 [AUSCULT_NETFT_HTTP_PORT]."""

import os
import time

import pytest

from rig.netft.config import NetFTConfig
from rig.netft.driver import NetFTDriver


@pytest.mark.hardware
def test_real_sensor_streams_with_its_own_calibration() -> None:
    config = NetFTConfig(
        host=os.environ["AUSCULT_NETFT_HOST"],
        http_port=int(os.environ.get("AUSCULT_NETFT_HTTP_PORT", "80")),
    )
    with NetFTDriver(config) as ft:
        assert ft.calibration.counts_per_force > 0
        ft.wait_for_sample(1.0, after_seq=ft.start_streaming())
        time.sleep(1.0)
        health = ft.health()
    assert health.received > 500
    assert health.loss_fraction < 0.001
    assert health.ft_stalled == 0
