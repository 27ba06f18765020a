"""On the real rig: AUSCULT_HARDWARE=1 AUSCULT_L515_SERIAL=f0xxxxxx (an L515 on USB 3)."""

import numpy as np
import pytest

from rig.l515.config import L515Config
from rig.l515.driver import L515Camera


@pytest.mark.hardware
def test_real_l515_streams_30_fps_with_its_factory_calibration() -> None:
    with L515Camera(L515Config()) as cam:  # serial from $AUSCULT_L515_SERIAL
        info = cam.identity
        model = cam.camera_model
        pairs = [cam.read() for _ in range(61)]
        stats = cam.stats()
    assert info.product_line == "L500"
    assert info.depth_units_m == pytest.approx(0.00025)
    # Per-unit calibration near the nominal FOV (devices.md: fx ~731 / 914 px).
    assert model.depth.fx == pytest.approx(731, rel=0.05)
    assert model.color.fx == pytest.approx(914, rel=0.05)
    baseline = float(np.linalg.norm(model.depth_to_color.T_color_depth[:3, 3]))
    assert 0.005 < baseline < 0.05
    stamps = np.array([p.depth_timestamp_ms for p in pairs])
    assert np.median(np.diff(stamps)) == pytest.approx(1000 / 30, rel=0.05)
    assert stats.depth_gaps == 0
    assert pairs[-1].depth_mm.shape == (768, 1024)
