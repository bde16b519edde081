"""What the file fuzzing (tests/project/test_fuzz_files.py) and the cases it found
(tests/project/test_fuzz_found.py) share: the simulator whose saved state is fuzzed, and
hand-built hostile archives (an ``.npy`` header claiming any shape, a zip of given members,
a zip entry lying about its size).
"""

from __future__ import annotations

import io
import struct
import zipfile
from pathlib import Path

import numpy as np

STATE = {
    "preset": "faults-heavy",
    "overrides": {"sim.duration": 1.0},
    "batch_size": 2,
    "controller": "ppc",
}


def npy_with_header(shape: tuple, descr: str = "<f8") -> bytes:
    """An ``.npy`` whose header claims ``shape`` and that holds 64 bytes of data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue() + bytes(64)


def write_zip(path: Path, members: dict[str, bytes]) -> None:
    with zipfile.ZipFile(path, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)


def lie_about_size(data: bytes) -> bytes:
    """The archive with its first central-directory entry claiming 4 GiB unpacked."""
    at = data.find(b"PK\x01\x02")
    return data[: at + 24] + struct.pack("<I", 0xFFFFFFFF) + data[at + 28 :]
