"""Pictures of an HTML replay taken by headless Chromium (for figures, the
README gallery and the browser test).

Chromium renders the page's WebGL on the CPU (SwiftShader), with name
resolution switched off, so a picture also shows that the replay works with
no network. Debian's package is ``chromium``; ``$USM_CHROMIUM`` names another
binary.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from usm_dyn.errors import ViewerError
from usm_dyn.storage import write_atomic

#: Binaries tried in order when ``$USM_CHROMIUM`` is not set.
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

#: Virtual time the page gets before the picture [ms]: the scene's commands
#: are decoded asynchronously, and the replay's seek waits for them.
BUDGET_MS = 10000


def find_chromium() -> str:
    """Path of a Chromium binary.

    Raises:
        ViewerError: none found (with how to install one).
    """
    named = os.environ.get("USM_CHROMIUM")
    if named:
        path = shutil.which(named)
        if path is None:
            raise ViewerError(f"$USM_CHROMIUM names {named!r}, which is not an executable")
        return path
    for name in CANDIDATES:
        path = shutil.which(name)
        if path is not None:
            return path
    raise ViewerError(
        "no Chromium found (tried " + ", ".join(CANDIDATES) + "); install Debian's `chromium` "
        "package (apt-get install chromium) or set $USM_CHROMIUM"
    )


def _chromium(args: list[str], timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="usm-chromium-") as profile:
        command = [
            find_chromium(),
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--no-first-run",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1",
            f"--virtual-time-budget={BUDGET_MS}",
            *args,
        ]
        # Chromium starts helper processes of its own: run it in a process group
        # of its own and end the whole group, whatever happens (a timeout, an
        # interrupt, a failing test), so that no renderer outlives the call.
        try:
            proc = subprocess.Popen(
                command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
            )
        except OSError as exc:
            raise ViewerError(f"cannot run Chromium: {exc}") from exc
        try:
            stdout, stderr = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            raise ViewerError(f"Chromium did not finish within {timeout:g} s") from exc
        finally:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    if proc.returncode != 0:
        tail = "; ".join(stderr.strip().splitlines()[-3:])
        raise ViewerError(f"Chromium failed (exit {proc.returncode}): {tail}")
    return subprocess.CompletedProcess(command, proc.returncode, stdout, stderr)


def page_url(html: str | Path, t: float | None = None) -> str:
    """``file://`` address of a replay, opened paused at ``t`` [s] if given."""
    url = Path(html).resolve().as_uri()
    return url if t is None else f"{url}#t={float(t):g}"


def screenshot(
    html: str | Path,
    png: str | Path,
    t: float | None = None,
    size: tuple[int, int] = (960, 640),
    timeout: float = 120.0,
) -> Path:
    """Take a picture of an HTML replay (written atomically).

    Args:
        html: The replay (:func:`usm_dyn.viewer.meshcat_viewer.export_html`).
        png: The picture to write.
        t: Animation time [s] (``None``: the page as it opens, playing from 0).
        size: Window width and height [px].
        timeout: Longest wait for Chromium [s].

    Raises:
        ViewerError: no Chromium, or it failed.
    """
    html = Path(html)
    if not html.is_file():
        raise ViewerError(f"no HTML replay at {html}")
    return screenshot_url(page_url(html, t), png, size, timeout)


def screenshot_url(url: str, png: str | Path, size: tuple[int, int] = (960, 640), timeout: float = 120.0) -> Path:
    """Take a picture of the page at ``url`` (e.g. a live viewer's address), as :func:`screenshot`."""
    width, height = size
    with tempfile.TemporaryDirectory(prefix="usm-shot-") as folder:
        shot = Path(folder) / "shot.png"  # Chromium picks the format by the suffix
        _chromium([f"--window-size={int(width)},{int(height)}", f"--screenshot={shot}", url], timeout)
        if not shot.is_file() or shot.stat().st_size == 0:
            raise ViewerError("Chromium wrote no picture")
        data = shot.read_bytes()
    return write_atomic(png, lambda fh: fh.write(data))


def rendered_dom(html: str | Path, t: float | None = None, timeout: float = 120.0) -> str:
    """The page's DOM after its scripts ran (``--dump-dom``): shows, for
    instance, that the replay's seek to ``t`` happened."""
    return _chromium(["--dump-dom", page_url(html, t)], timeout).stdout
