"""The light 3D viewer (kinetext/render/html.py + viewer.html): small, offline, the motion embedded exactly (whole
mm), and, in a real headless Chromium, the page reports the frame count, the figure moves with the clock, play /
pause / speed / orbit / zoom act, and several takes share one clock."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest
from synthetic_motion import walking_turning

from kinetext.render.html import MAX_TAKES, Take, viewer_data, viewer_page, write_html, write_takes_html

LIMIT_BYTES = 500_000  # issue 32: a 10 s motion's page


def embedded(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="kinetext-data">(.*?)</script>', page, re.S)
    assert m, "no embedded data"
    return json.loads(m.group(1))


def decode(take: dict, joints: int = 21) -> np.ndarray:
    return np.cumsum(np.asarray(take["delta"], dtype=np.int64).reshape(take["frames"], joints, 3), axis=0)


def at_rate(p: np.ndarray, fps: float, to: float) -> np.ndarray:
    """Linear resampling (a walk keeps its speed: the page's size depends on the motion per frame)."""
    t = np.arange(0, (len(p) - 1) / fps + 1e-9, 1 / to)
    flat = p.reshape(len(p), -1)
    cols = [np.interp(t, np.arange(len(p)) / fps, flat[:, k]) for k in range(flat.shape[1])]
    return np.stack(cols, axis=-1).reshape(len(t), *p.shape[1:]).astype(np.float32)


def test_a_10_s_motion_is_small_offline_and_embedded_to_the_mm(tmp_path):
    for fps in (12.5, 240.0):  # the generator's rate and export's highest (render.export.MAX_FPS)
        p = at_rate(walking_turning(126), 12.5, fps)
        out = write_html(tmp_path / f"v{fps:g}.html", p, fps, "a person walks")
        page = out.read_text(encoding="utf-8")
        assert out.stat().st_size <= LIMIT_BYTES, (fps, out.stat().st_size)
        assert not re.search(r"https?://|<link|\bsrc=|\bimport\(|fetch\(|XMLHttpRequest", page)  # nothing fetched
        d = embedded(page)
        assert d["takes"][0]["frames"] == len(p) and d["takes"][0]["fps"] == fps and d["title"] == "a person walks"
        np.testing.assert_array_equal(decode(d["takes"][0]), np.rint(p.astype(np.float64)))
    assert (tmp_path / "v12.5.html").stat().st_size < 60_000  # the motion's ~27 kB + the viewer's ~15 kB


def test_a_sentence_cannot_leave_its_script(tmp_path):
    nasty = "</script><script>alert(1)</script> & <!-- __DATA__ __TITLE__"
    page = viewer_page([Take(walking_turning(3), 12.5, nasty)], nasty)
    assert page.count("</script>") == 2 and "<script>alert" not in page
    assert embedded(page)["title"] == nasty and embedded(page)["takes"][0]["label"] == nasty
    assert "<title>&lt;/script&gt;" in page


def test_bad_requests_are_refused_with_a_reason(tmp_path):
    p = walking_turning(5)
    with pytest.raises(ValueError, match=r"v\.txt: an interactive view must end in \.html"):
        write_html(tmp_path / "v.txt", p, 12.5)
    with pytest.raises(ValueError, match="no motion to show"):
        viewer_data([])
    with pytest.raises(ValueError, match=f"at most {MAX_TAKES}"):
        viewer_data([Take(p, 12.5)] * (MAX_TAKES + 1))
    with pytest.raises(ValueError, match="html take 1"):
        viewer_data([Take(p, 12.5), Take(p[:, :5], 12.5)])
    assert not (tmp_path / "v.txt").exists()


# ---- in a real browser ----


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    from demo_fixtures import chrome, have_chromium

    if not have_chromium():
        msg = "headless Chromium not installed (apt-get install chromium chromium-driver)"
        if os.environ.get("KINETEXT_REQUIRE_DATA"):
            pytest.fail(msg + " and KINETEXT_REQUIRE_DATA is set", pytrace=False)
        pytest.skip(msg)
    pytest.importorskip("selenium")
    root = tmp_path_factory.mktemp("viewer-chrome")
    with chrome(root / "downloads", root / "profile", size=(1000, 600)) as d:
        yield d


def _canvas(d, k: int = 0) -> str:
    return d.execute_script("return document.querySelectorAll('canvas')[arguments[0]].toDataURL()", k)


def _errors(d) -> list:
    return [e for e in d.get_log("browser") if e["level"] == "SEVERE"]


@pytest.mark.browser
def test_the_page_plays_in_chromium(driver, tmp_path):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select, WebDriverWait

    p = walking_turning(40)
    out = write_html(tmp_path / "v.html", p, 12.5, "a person walks")
    d = driver
    d.get(out.as_uri())
    v = "return kinetextViewer."
    assert d.execute_script(v + "takes") == [{"label": "", "fps": 12.5, "frames": 40}]
    assert d.find_element(By.TAG_NAME, "body").get_attribute("data-frames") == "40"
    assert "frame 1 / 40" in d.find_element(By.ID, "clock").text

    d.execute_script("kinetextViewer.setTime(0)")
    first = _canvas(d)
    assert d.execute_script(v + "rootPosition(0)") == np.rint(p[0, 0]).tolist()
    d.execute_script("kinetextViewer.setTime(1.0)")  # frame 12 at 12.5 fps
    assert d.execute_script(v + "state()")["frames"] == [12]
    assert d.execute_script(v + "rootPosition(0)") == np.rint(p[12, 0]).tolist()
    assert _canvas(d) != first  # the figure moved
    assert "frame 13 / 40" in d.find_element(By.ID, "clock").text

    Select(d.find_element(By.ID, "speed")).select_by_visible_text("2")
    d.find_element(By.ID, "play").click()
    WebDriverWait(d, 10).until(lambda d: d.execute_script(v + "state()")["time"] > 1.3)
    d.find_element(By.ID, "play").click()  # pause
    s = d.execute_script(v + "state()")
    assert not s["playing"] and s["speed"] == 2
    assert d.execute_script(v + "state()")["time"] == s["time"]  # paused: the clock stands
    ActionChains(d).send_keys(" ").perform()  # space on the focused Play button: one toggle, not two
    assert d.execute_script(v + "state()")["playing"]
    d.execute_script("document.activeElement.blur()")
    ActionChains(d).send_keys(" ").perform()  # space anywhere else: the page's own key
    s = d.execute_script(v + "state()")
    assert not s["playing"]
    ActionChains(d).send_keys(Keys.ARROW_RIGHT).perform()  # one frame on
    assert d.execute_script(v + "state()")["frames"][0] == s["frames"][0] + 1

    canvas = d.find_element(By.CSS_SELECTOR, "canvas")
    before, picture = s, _canvas(d)
    ActionChains(d).move_to_element(canvas).click_and_hold().move_by_offset(80, 30).release().perform()
    s = d.execute_script(v + "state()")
    assert s["azimuth"] != before["azimuth"] and s["elevation"] != before["elevation"]
    assert _canvas(d) != picture  # the orbit turned the view
    d.execute_script("arguments[0].dispatchEvent(new WheelEvent('wheel', {deltaY: 300, cancelable: true}))", canvas)
    assert d.execute_script(v + "state()")["distance"] > s["distance"]
    d.find_element(By.ID, "follow").click()
    assert d.execute_script(v + "state()")["follow"] is False
    assert _errors(d) == []


@pytest.mark.browser
def test_takes_side_by_side_share_one_clock(driver, tmp_path):
    from selenium.webdriver.common.by import By

    takes = [Take(walking_turning(50), 12.5, "seed 0"), Take(walking_turning(90), 30.0, "seed 1"),
             Take(walking_turning(20), 12.5, "seed 2")]  # fmt: skip
    out = write_takes_html(tmp_path / "takes.html", takes, "a person walks")
    d = driver
    d.get(out.as_uri())
    assert [t["frames"] for t in d.execute_script("return kinetextViewer.takes")] == [50, 90, 20]
    assert len(d.find_elements(By.CSS_SELECTOR, ".panel canvas")) == 3
    assert [e.text for e in d.find_elements(By.CSS_SELECTOR, ".panel .label")] == ["seed 0", "seed 1", "seed 2"]
    assert d.execute_script("return kinetextViewer.duration") == pytest.approx(49 / 12.5)
    d.execute_script("kinetextViewer.setTime(2.0)")
    assert d.execute_script("return kinetextViewer.state().frames") == [25, 60, 19]  # the short take holds its end
    pictures = [_canvas(d, k) for k in range(3)]
    d.execute_script("kinetextViewer.setTime(0.5)")
    moved = [_canvas(d, k) != pictures[k] for k in range(3)]
    assert moved == [True, True, True]
    assert _errors(d) == []
