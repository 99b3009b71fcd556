"""Shared by the demo tests and experiments/demo_screenshot.py: a tiny trained checkpoint, a served demo, and a
headless Chromium driven through selenium (the system's chromium + chromedriver; nothing is downloaded)."""

from __future__ import annotations

import os
import shutil
import time
from contextlib import contextmanager
from pathlib import Path

CHROMIUM = Path(os.environ.get("KINETEXT_CHROMIUM", "/usr/bin/chromium"))
CHROMEDRIVER = Path(os.environ.get("KINETEXT_CHROMEDRIVER", "/usr/bin/chromedriver"))
CHROME_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)

_cache: dict[str, Path] = {}


def tiny_checkpoint(bandai_dir: Path, root: Path) -> Path:
    """`kinetext train --preset cpu --max-steps 3` on 4 real Bandai clips with GloVe words (once per process)."""
    if "ckpt" not in _cache:
        from model_fixtures import real_store

        from kinetext import cli

        store = real_store(bandai_dir, root / "store", n=4, max_frames=24)
        out = root / "run"
        argv = ["train", "--data", str(store.path), "--out", str(out), "--preset", "cpu", "--max-steps", "3",
                "--batch-size", "4", "--text-encoder", "glove", "--text-cache", str(root / "words"),
                "--threads", "1", "--no-progress"]  # fmt: skip
        assert cli.main(argv) == 0
        _cache["ckpt"] = out / "latest.safetensors"
    return _cache["ckpt"]


@contextmanager
def served_demo(config):
    """Launch the demo on a free loopback port; yield (backend, url); close it afterwards."""
    from kinetext.demo.app import DemoBackend, serve

    backend = DemoBackend(config)
    demo, url = serve(backend, "127.0.0.1", None, block=False)
    try:
        yield backend, url
    finally:
        demo.close()


@contextmanager
def chrome(download_dir: Path, profile_dir: Path, size=(1400, 1000)):
    """A headless Chromium with a fresh profile that saves downloads into `download_dir`."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = str(CHROMIUM)
    for flag in CHROME_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={profile_dir}")
    opts.add_argument(f"--window-size={size[0]},{size[1]}")
    opts.add_experimental_option(
        "prefs", {"download.default_directory": str(download_dir), "download.prompt_for_download": False}
    )
    driver = webdriver.Chrome(options=opts, service=Service(executable_path=str(CHROMEDRIVER)))
    try:
        driver.execute_cdp_cmd("Page.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(download_dir)})
        yield driver
    finally:
        driver.quit()


def generate_in_page(driver, url: str, sentence: str, seconds: float | None = None, timeout: float = 60.0):
    """Open the demo, type `sentence`, press Generate; return the <video> element once it has a source."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support import expected_conditions as EC
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(url)
    wait = WebDriverWait(driver, timeout)
    box = wait.until(EC.element_to_be_clickable((By.CSS_SELECTOR, "#sentence textarea")))
    box.send_keys(Keys.CONTROL, "a")
    box.send_keys(Keys.DELETE)
    box.send_keys(sentence)
    if seconds is not None:
        num = driver.find_element(By.CSS_SELECTOR, "#seconds input[type=number]")
        num.send_keys(Keys.CONTROL, "a")
        num.send_keys(str(seconds), Keys.TAB)
    driver.find_element(By.CSS_SELECTOR, "#generate").click()
    return wait.until(lambda d: _video_with_src(d))


def _video_with_src(driver):
    from selenium.webdriver.common.by import By

    for v in driver.find_elements(By.CSS_SELECTOR, "#video video"):
        if v.get_attribute("src"):
            return v
    return None


def download_link(driver, ext: str, timeout: float = 30.0):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    def find(d):
        for a in d.find_elements(By.CSS_SELECTOR, "#downloads a"):
            if (a.get_attribute("href") or "").split("?")[0].endswith(ext):
                return a
        return None

    return WebDriverWait(driver, timeout).until(find)


def wait_for_download(folder: Path, ext: str, timeout: float = 30.0) -> Path:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        done = [p for p in folder.glob(f"*{ext}") if p.stat().st_size > 0]
        if done and not list(folder.glob("*.crdownload")):
            return done[0]
        time.sleep(0.2)
    raise TimeoutError(f"no {ext} file appeared in {folder} within {timeout} s: {sorted(os.listdir(folder))}")


def have_chromium() -> bool:
    return CHROMIUM.exists() and CHROMEDRIVER.exists() and shutil.which(str(CHROMIUM)) is not None
