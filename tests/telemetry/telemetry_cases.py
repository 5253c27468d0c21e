"""Small hand-written dataset files for the telemetry tests (imported by the test modules)."""

import json
from pathlib import Path

import numpy as np
import pytest

from orbcal.errors import DatasetError
from orbcal.telemetry.reader import read_dataset

# 11 gyro rows over 0..1 s, 6 star rows over 0..1 s; the star rows flip sign at t = 0.4
GYRO_CSV = "t,wx,wy,wz\n" + "".join(
    f"{0.1 * k:.1f},{1e-3 * k},{-2e-3},{3e-4}\n" for k in range(11)
)
_Q = np.array([[np.cos(0.05 * k), np.sin(0.05 * k), 0.0, 0.0] for k in range(6)])
_Q[2:4] *= -1
STAR_CSV = "t,q0,q1,q2,q3,valid\n" + "".join(
    f"{0.2 * k:.1f},{q[0]:.17g},{q[1]:.17g},{q[2]:.17g},{q[3]:.17g},1\n" for k, q in enumerate(_Q)
)
STAR_Q = _Q


def make(folder: Path, *, gyro=GYRO_CSV, star=STAR_CSV, meta=None, gyro_name="gyro.csv",
         star_name="star.csv", files=None) -> Path:
    """Write a dataset folder from texts (``None`` leaves the file out); ``meta`` a dict or text."""
    folder.mkdir(parents=True, exist_ok=True)
    if gyro is not None:
        _put(folder / gyro_name, gyro)
    if star is not None:
        _put(folder / star_name, star)
    if meta is not None:
        _put(folder / "meta.json", meta if isinstance(meta, str | bytes) else json.dumps(meta))
    for name, content in (files or {}).items():
        _put(folder / name, content)
    return folder


def _put(path: Path, content) -> None:
    path.write_bytes(content if isinstance(content, bytes) else content.encode())


def rejects(folder: Path, *fragments: str) -> str:
    """Assert ``read_dataset`` rejects the folder with one line holding every fragment."""
    with pytest.raises(DatasetError) as info:
        read_dataset(folder)
    msg = str(info.value)
    assert "\n" not in msg, msg
    for fragment in fragments:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"
    return msg


def replace_line(text: str, line: int, new: str) -> str:
    """The text with its 1-based ``line`` replaced."""
    lines = text.splitlines(keepends=True)
    lines[line - 1] = new + "\n"
    return "".join(lines)
