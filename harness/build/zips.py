"""An FMU's archive read whole and written again, atomically: what `isolate` and
`install_loader` do to the file pythonfmu's builder made."""
from __future__ import annotations

import os
import zipfile
from pathlib import Path


def read_entries(fmu_path: Path) -> dict[str, tuple[zipfile.ZipInfo, bytes]]:
    """Every entry of the archive ``fmu_path``, in its order: name -> (ZipInfo, data)."""
    with zipfile.ZipFile(fmu_path) as z:
        return {info.filename: (info, z.read(info)) for info in z.infolist()}


def write_entries(fmu_path: Path, entries, step: str, compression: int = zipfile.ZIP_STORED) -> None:
    """Write the archive ``fmu_path`` again from ``entries`` ((ZipInfo, data) in order),
    atomically: staged as ``.NAME.STEP.tmp`` beside it, then moved over it; the old file
    stays if anything fails. Each entry keeps its ZipInfo's compression and attributes."""
    fmu_path = Path(fmu_path)
    staged = fmu_path.with_name(f".{fmu_path.name}.{step}.tmp")
    try:
        with zipfile.ZipFile(staged, "w", compression) as z:
            for info, data in entries:
                z.writestr(info, data)
        os.replace(staged, fmu_path)
    finally:
        staged.unlink(missing_ok=True)


def renamed(info: zipfile.ZipInfo, name: str) -> zipfile.ZipInfo:
    """A copy of ``info`` named ``name``: its date, compression and attributes."""
    copy = zipfile.ZipInfo(name, date_time=info.date_time)
    copy.compress_type, copy.external_attr = info.compress_type, info.external_attr
    return copy


def executable(name: str, date_time) -> zipfile.ZipInfo:
    """The entry of a new executable file (a binary): deflated, mode 0755."""
    info = zipfile.ZipInfo(name, date_time=date_time)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = 0o755 << 16
    return info
