"""The exported meshcat page renders in a real browser (headless Chromium, software
WebGL) from file://, after its server is gone.

Skipped, with the reason, when no Chromium/Chrome is installed (CI installs Debian's
`chromium` in .ci/run).
"""
import numpy as np
import pytest
from PIL import Image

from cfmpfc.models.cassie import load_cassie
from cfmpfc.terrain import stepping_stones
from cfmpfc.viz import page
from cfmpfc.viz.meshcat_viewer import MeshcatViewer

BROWSER = page.find_chromium()
needs_browser = pytest.mark.skipif(BROWSER is None, reason="no Chromium/Chrome installed "
                                   "(apt-get install chromium) to render the meshcat page")


def assert_scene_drawn(png):
    """Not blank, and the terrain (green tops, grey sides) and the robot are visible.

    An empty meshcat scene (background + grid) fails the last three checks; a page whose
    JS did not run is one flat colour and fails the first two.
    """
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert rgb.shape == (600, 800, 3)
    pixels = rgb.reshape(-1, 3)
    assert pixels.std(axis=0).max() > 10.0
    assert len(np.unique(pixels, axis=0)) > 50
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    green = (g > r + 40) & (g > b + 20)                     # foothold tops (0x2e9e5b, lit)
    grey = (abs(r - g) < 12) & (abs(g - b) < 12) & (r > 90) & (r < 200)   # box sides
    white = (r > 215) & (g > 215) & (b > 215)               # Cassie's light-grey meshes
    assert green.mean() > 0.02, f"foothold pixels: {green.mean():.4f}"
    assert grey.mean() > 0.02, f"terrain pixels: {grey.mean():.4f}"
    assert white.sum() > 200, f"robot pixels: {white.sum()}"


@pytest.fixture(scope="module")
def cassie():
    return load_cassie()


@needs_browser
def test_exported_page_renders_offline(tmp_path, cassie):
    with MeshcatViewer(cassie) as viewer:
        viewer.add_terrain(stepping_stones(np.random.default_rng(0)))
        html = viewer.save_html(tmp_path / "scene.html")
    # the server is gone now: the page can only be drawn from what it embeds
    assert_scene_drawn(page.screenshot(html, tmp_path / "page.png", budget_ms=5000,
                                       browser=BROWSER))

