"""What every output folder records beside its results: version, git revision, inputs."""

import subprocess
from datetime import UTC, datetime
from pathlib import Path

from orbcal import __version__

__all__ = ["provenance", "git_revision"]


def git_revision() -> str:
    """The git revision of the orbcal source tree, or ``"unknown"`` outside a checkout."""
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "-C", str(here), "rev-parse", "--short=12", "HEAD"],
                             capture_output=True, text=True, timeout=5, check=False)
        rev = out.stdout.strip()
        if out.returncode != 0 or not rev:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=False).stdout.strip()
        return rev + ("-dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance(**inputs) -> dict:
    """``{"orbcal_version", "git_revision", "created_utc", **inputs}``."""
    return {"orbcal_version": __version__, "git_revision": git_revision(),
            "created_utc": datetime.now(UTC).isoformat(timespec="seconds"), **inputs}
