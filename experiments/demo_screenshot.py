"""Screenshot of the web demo for the README, made by driving the real page in headless Chromium.

    python experiments/demo_screenshot.py [--checkpoint PATH] [--out docs/img/demo.png] [--sentence TEXT]

Serves the demo on a free loopback port, types the sentence, presses Generate, waits for the video and the 3D
view, and saves the browser window as a PNG (written atomically). Also prints the request's timing.
Uses the same browser helpers as tests/test_demo_browser.py (tests/demo_fixtures.py).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


def main(argv: list[str] | None = None) -> int:
    from demo_fixtures import chrome, generate_in_page, served_demo
    from selenium.webdriver.support.ui import WebDriverWait

    from kinetext.demo.app import EXAMPLES, DemoConfig

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="checkpoint (default: the bundled one)")
    ap.add_argument("--out", default=str(REPO / "docs" / "img" / "demo.png"))
    ap.add_argument("--sentence", default=EXAMPLES[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--size", default="1400x1250", help="browser window WIDTHxHEIGHT")
    args = ap.parse_args(argv)
    w, h = (int(v) for v in args.size.lower().split("x"))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="kinetext-shot-") as tmp:
        tmp = Path(tmp)
        cfg = DemoConfig(checkpoint=Path(args.checkpoint) if args.checkpoint else None, workdir=tmp / "demo")
        with served_demo(cfg) as (_, url), chrome(tmp, tmp / "profile", size=(w, h)) as driver:
            t0 = time.perf_counter()
            generate_in_page(driver, url, args.sentence, seconds=args.seconds, timeout=120)
            print(f"request answered in the browser after {time.perf_counter() - t0:.1f} s")
            status = driver.find_element("css selector", "#status textarea").get_attribute("value")
            print(f"status: {status}")
            frame = driver.find_element("css selector", "#view iframe")
            driver.switch_to.frame(frame)
            WebDriverWait(driver, 60).until(lambda d: d.find_elements("css selector", ".panel canvas"))
            driver.switch_to.default_content()
            time.sleep(2)  # the video's first frames
            fd, part = tempfile.mkstemp(dir=out.parent, prefix=f".{out.stem}.", suffix=".png")
            os.close(fd)
            try:
                if not driver.save_screenshot(part):
                    raise OSError(f"{out}: the browser could not take a screenshot")
                os.chmod(part, 0o644)
                os.replace(part, out)
            finally:
                Path(part).unlink(missing_ok=True)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
