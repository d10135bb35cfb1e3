"""MAC counter and the cost table (one counter, one timer)."""

import pytest
import torch

from lightlab.models.backbone import VGGLite
from lightlab.models.cost import MacCounter, measure_variants


def test_vgglite_macs_hand_computed():
    # conv MACs = H*W*Cout*Cin*9 at each conv's resolution (128, 64, 32, 32 px)
    expect = 128 * 128 * 16 * 27 + 64 * 64 * 32 * 16 * 9 + 32 * 32 * 64 * 32 * 9 + 32 * 32 * 64 * 64 * 9
    assert expect == 82_575_360
    for att in ("none", "eca", "simam"):
        m = VGGLite("XS", att)
        c = MacCounter(m)
        with torch.no_grad():
            m(torch.rand(1, 3, 128, 128))
        c.close()
        eca_macs = 0 if att != "eca" else 3 * (16 + 32 + 64 + 64)  # Conv1d k=3 over C channels
        assert c.macs == expect + eca_macs
        acts = 128 * 128 * 16 + 64 * 64 * 32 + 2 * 32 * 32 * 64
        assert c.attn_flops == {"none": 0, "eca": 2 * acts, "simam": 8 * acts}[att]


@pytest.mark.slow
def test_measure_variants_table():
    res = measure_variants([("rgbd", "none"), ("rgbd", "simam"), ("rgb", "eca")], "XS", (48, 64), runs=50,
                           img_px=64, det_px=64, n_points=64)
    assert res["rgbd-none"]["params"] == res["rgbd-simam"]["params"]
    assert res["rgbd-simam"]["attn_flops_total"] > 0 == res["rgbd-none"]["attn_flops_total"]
    assert set(res["rgb-eca"]["stages"]) == {"detector", "selector", "composition"}
    assert all(s["latency_ms"] > 0 for r in res.values() for s in r["stages"].values())
