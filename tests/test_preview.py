"""`lightlab preview`: views as rows, levels as columns, labelled tiles."""

import numpy as np
import pytest

from lightlab.cli import main
from lightlab.io.atomic import read_png
from tests.helpers_recipe import tiny_recipe, write_recipe


@pytest.mark.slow
def test_preview_grid_shape(tmp_path, capsys):
    recipe = write_recipe(tmp_path, tiny_recipe())
    out = tmp_path / "prev.png"
    assert main(["preview", str(recipe), "--out", str(out), "--views", "2", "--spp", "2", "--width", "48"]) == 0
    img = read_png(out)
    # 3 levels x 48 px tiles (+4 px gaps), 2 views x (36 px + 16 px label band + 4 px)
    assert img.shape[1] == 3 * (48 + 4) + 4
    assert img.shape[0] == 2 * (36 + 16 + 4) + 4
    # the L5 column (fixed exposure) is brighter than the L1 column
    left = img[20:50, 4:52].mean()
    right = img[20:50, 4 + 2 * 52:52 + 2 * 52].mean()
    assert right > left
    assert "wrote" in capsys.readouterr().out


def test_scale_view_keeps_principal_point_convention():
    from lightlab.plan.views import scale_view
    from lightlab.types import ViewSpec

    K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    v = ViewSpec(0, K, 64, 48, np.eye(3), np.zeros(3), 1, 2)
    s = scale_view(v, 32)
    assert s.width == 32 and s.height == 24
    assert s.K[0, 2] == pytest.approx(15.5) and s.K[1, 2] == pytest.approx(11.5)
    assert s.K[0, 0] == pytest.approx(50.0)
