"""A headless Chromium that opens the viewer's page, so that the page can be rendered without a
person's browser (``throwopt view --screenshot``, the viewer's browser test).

:func:`find_chromium` looks for ``$THROWOPT_CHROMIUM``, then ``chromium``,
``chromium-browser``, ``google-chrome`` and ``google-chrome-stable`` on the ``PATH``.
:class:`HeadlessBrowser` starts it on a URL with a profile folder of its own and stops it by
its own pid. Without a GPU, Chromium draws WebGL in software (SwiftShader).
"""

from __future__ import annotations

import logging
import os
import shutil
import subprocess
import tempfile
from types import TracebackType

from throwopt.errors import ConfigError

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

__all__ = ["CHROMIUM_NAMES", "HeadlessBrowser", "find_chromium"]

#: The programs looked for on the ``PATH``, in order.
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """The Chromium to run, or None when there is none."""
    given = os.environ.get("THROWOPT_CHROMIUM")
    if given:
        return shutil.which(given) or (given if os.access(given, os.X_OK) else None)
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


class HeadlessBrowser:
    """Chromium, headless, on ``url`` until :meth:`close` (a context manager).

    Raises:
        ConfigError: no Chromium found (:func:`find_chromium`), or it cannot be started.
    """

    def __init__(self, url: str, *, width: int = 960, height: int = 600) -> None:
        program = find_chromium()
        if program is None:
            raise ConfigError(
                "no Chromium found (looked for $THROWOPT_CHROMIUM and "
                + ", ".join(CHROMIUM_NAMES)
                + "): install one, or open the page in a browser yourself"
            )
        self._profile = tempfile.TemporaryDirectory(prefix="throwopt-chromium-")
        args = [
            program,
            "--headless=new",
            "--no-sandbox",
            "--no-first-run",
            "--disable-extensions",
            "--enable-unsafe-swiftshader",
            "--mute-audio",
            f"--window-size={int(width)},{int(height)}",
            f"--user-data-dir={self._profile.name}",
            # kept open until closed: without a debugging port, headless Chromium would exit
            # after the page loaded
            "--remote-debugging-port=0",
            url,
        ]
        try:
            self.process = subprocess.Popen(
                args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
            )
        except OSError as exc:
            self._profile.cleanup()
            raise ConfigError(f"{program}: cannot be started ({exc})") from exc
        logger.info("headless %s pid %d on %s", program, self.process.pid, url)

    @property
    def pid(self) -> int:
        return int(self.process.pid)

    def close(self) -> None:
        """Stop it (its own pid) and remove its profile."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10.0)
        self._profile.cleanup()

    def __enter__(self) -> HeadlessBrowser:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
