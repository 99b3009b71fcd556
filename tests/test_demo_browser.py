"""End to end in a real headless Chromium: type a sentence, press Generate, see the video, download a BVH that
parses; an empty sentence shows its error in the page."""

from __future__ import annotations

import os

import pytest
from demo_fixtures import (
    chrome,
    download_link,
    generate_in_page,
    have_chromium,
    served_demo,
    tiny_checkpoint,
    wait_for_download,
)

from kinetext.demo.app import DemoConfig
from kinetext.io.bvh import parse_bvh, read_bvh

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def browser_ok():
    if not have_chromium():
        msg = (
            "headless Chromium not installed (/usr/bin/chromium and /usr/bin/chromedriver; "
            "apt-get install chromium chromium-driver)"
        )
        if os.environ.get("KINETEXT_REQUIRE_DATA"):
            pytest.fail(msg + " and KINETEXT_REQUIRE_DATA is set", pytrace=False)
        pytest.skip(msg)
    pytest.importorskip("selenium")


@pytest.fixture(scope="module")
def demo_url(browser_ok, bandai_dir, tmp_path_factory):
    import torch

    torch.set_num_threads(1)
    ckpt = tiny_checkpoint(bandai_dir, tmp_path_factory.mktemp("demo-ckpt"))
    cfg = DemoConfig(checkpoint=ckpt, workdir=tmp_path_factory.mktemp("demo-browser"), max_seconds=6.0)
    with served_demo(cfg) as (_, url):
        yield url


def test_generate_and_download_in_chromium(demo_url, tmp_path):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    downloads = tmp_path / "downloads"
    downloads.mkdir()
    with chrome(downloads, tmp_path / "profile") as driver:
        video = generate_in_page(driver, demo_url, "a person walks forward, then bows", seconds=2)
        assert video.tag_name == "video" and "kinetext.mp4" in video.get_attribute("src")
        status = driver.find_element(By.CSS_SELECTOR, "#status textarea").get_attribute("value")
        assert status.startswith("25 frames (2.0 s"), status
        frame = driver.find_element(By.CSS_SELECTOR, "#view iframe")
        assert frame.get_attribute("sandbox") == "allow-scripts"
        driver.switch_to.frame(frame)  # the interactive view loaded its 25 frames
        assert driver.execute_script("return kinetextViewer.takes[0].frames") == 25
        driver.switch_to.default_content()
        download_link(driver, ".bvh").click()
        bvh = wait_for_download(downloads, ".bvh")
        assert len(parse_bvh(bvh).motion) == 25
        assert read_bvh(bvh, rig="kinetext").positions.shape == (25, 21, 3)

        # an empty sentence: the page shows the message, no traceback
        box = driver.find_element(By.CSS_SELECTOR, "#sentence textarea")
        box.send_keys(Keys.CONTROL, "a")
        box.send_keys(Keys.DELETE)
        driver.find_element(By.CSS_SELECTOR, "#generate").click()
        WebDriverWait(driver, 30).until(lambda d: "type a sentence" in d.find_element(By.TAG_NAME, "body").text)
        body = driver.find_element(By.TAG_NAME, "body").text
        assert "Traceback" not in body
