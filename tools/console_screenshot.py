"""Take docs/console.png: the console during the demo, in headless Chromium (a tool, not a test).

Run inside the private network namespace, with the development tools installed (selenium):

    tools/netns_run.sh .venv/bin/python tools/console_screenshot.py --out /data/flights/demo docs/console.png

It runs ``dptracker-demo --console`` at a rate a busy machine keeps up with, opens the URL the demo
prints, waits until the track has run for a while and saves the page. The bag path in the REC badge is
``--out``'s: give one that reads well in the documentation.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
import time
from pathlib import Path

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--window-size=1400,1007")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("image", type=Path, help="the PNG to write")
    parser.add_argument("--out", type=Path, required=True, help="the demo's output folder (shown in the badge)")
    parser.add_argument("--after", type=float, default=12.0, help="seconds of tracking before the picture")
    args = parser.parse_args()

    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    demo = subprocess.Popen([str(Path(sys.executable).with_name("dptracker-demo")), "--console", "--rate", "6",
                             "--out", str(args.out)], stdout=subprocess.PIPE, text=True)
    try:
        url = None
        for line in demo.stdout:
            print(line, end="", flush=True)
            if (found := re.search(r"demo: console: open (\S+)", line)):
                url = found.group(1)
            if url and "playing" in line:
                break
        if url is None:
            raise SystemExit("the demo printed no console URL")
        options = webdriver.ChromeOptions()
        options.binary_location = str(CHROMIUM)
        for flag in FLAGS:
            options.add_argument(flag)
        driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
        try:
            driver.get(url)
            time.sleep(args.after)
            driver.save_screenshot(str(args.image))
        finally:
            driver.quit()
        print(f"wrote {args.image}")
    finally:
        demo.terminate()
        demo.wait(60)
    return 0


if __name__ == "__main__":
    sys.exit(main())
