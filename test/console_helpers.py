"""Helpers for the dptracker-console tests (no tests here): the console as a process, headless Chromium.

Chromium is Debian's (`chromium`, `chromium-driver`), driven by selenium through
/usr/bin/chromedriver; it runs inside the private network namespace of `make test`
with the flags below, so it reaches nothing but 127.0.0.1.
"""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from node_harness import NodeProcess

CONSOLE_EXECUTABLE = Path(sys.prefix) / "bin" / "dptracker-console"
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--window-size=1400,900"]
URL_PATTERN = re.compile(r"open (http://127\.0\.0\.1:\d+/\S*)")


class ConsoleProcess(NodeProcess):
    """dptracker-console with the given arguments (and token, through the environment), output to a log;
    ``prefix``: a command that execs the console (tools/hold_port.py); ``environment``: more variables."""

    def __init__(self, log_path: Path, *arguments: str, token: str | None = None, prefix=(), **environment: str):
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115  open for the process's life, closed by close()
        env = dict(os.environ, RCUTILS_LOGGING_BUFFERED_STREAM="0", PYTHONUNBUFFERED="1", **environment)
        env.pop("DPTRACKER_CONSOLE_TOKEN", None)
        if token is not None:
            env["DPTRACKER_CONSOLE_TOKEN"] = token
        self.process = subprocess.Popen([*prefix, str(CONSOLE_EXECUTABLE), *arguments], stdout=self._log,
                                        stderr=subprocess.STDOUT, env=env)

    def wait_url(self, timeout: float = 60.0) -> str:
        """The URL the console printed to be opened (token included)."""
        deadline = time.monotonic() + timeout
        while not (match := URL_PATTERN.search(self.output())):
            if not self.running():
                pytest.fail(f"dptracker-console exited ({self.process.returncode}):\n{self.output()}")
            if time.monotonic() > deadline:
                pytest.fail(f"dptracker-console printed no URL in {timeout} s:\n{self.output()}")
            time.sleep(0.1)
        return match.group(1)


@pytest.fixture
def chromium(tmp_path):
    """A headless Chromium with a fresh profile, closed after the test."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    if not (CHROMIUM.exists() and CHROMEDRIVER.exists()):
        pytest.fail("Debian's chromium and chromium-driver are needed: apt-get install chromium chromium-driver "
                    "(.ci/run installs them)", pytrace=False)
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'chromium-profile'}"]:
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})   # for policy_violations()
    service = Service(executable_path=str(CHROMEDRIVER), log_output=str(tmp_path / "chromedriver.log"))
    driver = webdriver.Chrome(service=service, options=options)
    try:
        yield driver
    finally:
        driver.quit()


def policy_violations(driver) -> list[str]:
    """What the page's Content-Security-Policy blocked since the last call (Chromium reports it on the console)."""
    return [entry["message"] for entry in driver.get_log("browser") if "Content Security Policy" in entry["message"]]
