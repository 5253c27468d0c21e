"""The report opened in headless Chromium: every figure decodes, every table shows.

The page's own self-check (a tiny script run on load, see :mod:`orbcal.report.html`) writes
its findings into ``<body>``'s data attributes; ``--dump-dom`` returns the DOM after it ran.
Without Chromium the test is skipped (with the reason) outside CI and fails in CI
(``CI=true``), where ``.ci/run`` installs Debian's ``chromium``.
"""

import os
import re
import shutil
import subprocess

import pytest

from orbcal.report import FIGURE_FILES

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--disable-extensions", "--virtual-time-budget=10000"]


def _chromium():
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    if os.path.exists("/usr/bin/chromium"):
        return "/usr/bin/chromium"
    reason = "headless Chromium not found (install Debian's 'chromium' package to run this test)"
    if os.environ.get("CI") == "true":
        pytest.fail(reason + "; CI=true: it must be there")
    print(reason)
    pytest.skip(reason)


def _run(exe, args, tmp_path):
    env = dict(os.environ, HOME=str(tmp_path))
    out = subprocess.run([exe, *FLAGS, f"--user-data-dir={tmp_path / 'profile'}", *args], capture_output=True,
                         timeout=90, env=env, check=False)
    assert out.returncode == 0, out.stderr.decode(errors="replace")[-2000:]
    return out.stdout.decode("utf-8", errors="replace")


def test_report_loads_in_chromium(full_report, tmp_path):
    exe = _chromium()
    path, _ = full_report
    dom = _run(exe, ["--dump-dom", path.resolve().as_uri()], tmp_path)
    body = re.search(r"<body([^>]*)>", dom)
    assert body, dom[:500]
    attrs = dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))
    assert attrs.get("self-check") == "done", f"the page's self-check did not run: {body.group(0)}"
    assert int(attrs["images-total"]) == len(FIGURE_FILES)
    assert attrs["images-ok"] == attrs["images-total"], attrs
    assert int(attrs["tables-total"]) >= 7
    assert attrs["tables-shown"] == attrs["tables-total"], attrs
    assert "Closed-loop slew and hold" in dom


def test_report_screenshot_is_not_blank(full_report, tmp_path):
    import matplotlib.image as mpimg
    import numpy as np

    exe = _chromium()
    path, _ = full_report
    shot = tmp_path / "shot.png"
    _run(exe, ["--hide-scrollbars", "--window-size=1200,2400", f"--screenshot={shot}", path.resolve().as_uri()],
         tmp_path)
    img = mpimg.imread(shot)
    assert img.shape[0] == 2400 and img.shape[1] == 1200
    assert float(np.std(img[..., :3])) > 0.05  # text, tables and a figure, not an empty page


def test_missing_chromium_skips_outside_ci_and_fails_in_ci(monkeypatch):
    monkeypatch.setattr(shutil, "which", lambda name: None)
    monkeypatch.setattr(os.path, "exists", lambda p: False)
    monkeypatch.delenv("CI", raising=False)
    with pytest.raises(pytest.skip.Exception, match="Chromium not found"):
        _chromium()
    monkeypatch.setenv("CI", "true")
    with pytest.raises(pytest.fail.Exception, match="CI=true"):
        _chromium()
