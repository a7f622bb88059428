"""Files: the CSV schema of the records, validated reading, atomic writing, checksums.

Records are plain CSV, one row per sample, units in the column names. Reading validates
and names the file, column and row of the first problem; nothing is unpickled or evaluated.
Writing goes to a temporary file in the target folder and is renamed into place, so an
interrupted run never leaves a half-written file.
"""

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

FIELD_COLUMNS = ["mx_nT", "my_nT", "mz_nT"]
ATTITUDE_COLUMNS = ["yaw_deg", "pitch_deg", "roll_deg"]
#: Required columns of each record kind (extra columns are kept).
SCHEMA = {
    "thermal_chamber": ["temperature_C", "position", *FIELD_COLUMNS],
    "turntable": ["time_s", "temperature_C", *ATTITUDE_COLUMNS, *FIELD_COLUMNS],
    "flight": ["time_s", "temperature_C", *ATTITUDE_COLUMNS, *FIELD_COLUMNS],
}
TEXT_COLUMNS = {"position"}
#: Decimal places written per column: readings to 0.001 nT, angles to 1e-6 deg.
DECIMALS = {"time_s": 5, "temperature_C": 4, "yaw_deg": 6, "pitch_deg": 6, "roll_deg": 6,
            "mx_nT": 3, "my_nT": 3, "mz_nT": 3}


class InputError(ValueError):
    """A file or argument that cannot be used; the message names where and what."""


def read_record(path, kind) -> pd.DataFrame:
    """Read and validate one record CSV of ``kind`` (a key of :data:`SCHEMA`)."""
    path = Path(path)
    if kind not in SCHEMA:
        raise ValueError(f"kind: expected one of {sorted(SCHEMA)}, got {kind!r}")
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        df = pd.read_csv(path, dtype={c: str for c in TEXT_COLUMNS})
    except pd.errors.EmptyDataError:
        raise InputError(f"{path}: the file is empty (expected a header and rows)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a readable CSV file ({exc})") from None
    missing = [c for c in SCHEMA[kind] if c not in df.columns]
    if missing:
        raise InputError(
            f"{path}: missing column(s) {missing}; found {list(df.columns)}; "
            f"a {kind} record needs {SCHEMA[kind]}"
        )
    if df.empty:
        raise InputError(f"{path}: no data rows")
    for col in SCHEMA[kind]:
        if col in TEXT_COLUMNS:
            continue
        values = pd.to_numeric(df[col], errors="coerce")
        bad = values.isna() & df[col].notna()
        if bad.any():
            row = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(
                f"{path}: column {col!r}, line {row + 2}: expected a number, "
                f"found {df[col].iloc[row]!r}"
            )
        nonfinite = ~np.isfinite(values.to_numpy(dtype=float))
        if nonfinite.any():
            row = int(np.flatnonzero(nonfinite)[0])
            raise InputError(
                f"{path}: column {col!r}, line {row + 2}: expected a finite number, "
                f"found {df[col].iloc[row]!r}"
            )
        df[col] = values.astype(float)
    if "time_s" in SCHEMA[kind]:
        steps = np.diff(df["time_s"].to_numpy())
        if np.any(steps <= 0):
            row = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise InputError(f"{path}: column 'time_s', line {row + 2}: time must increase")
    return df


def _atomic_write(path, write):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", newline="\n", encoding="utf-8") as fh:
            write(fh)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_record(df: pd.DataFrame, path):
    """Write a record as CSV with fixed decimals per column (byte-identical on re-run)."""
    out = df.copy()
    for col, places in DECIMALS.items():
        if col in out.columns:
            out[col] = out[col].map(lambda v, p=places: f"{v:.{p}f}")
    _atomic_write(path, lambda fh: out.to_csv(fh, index=False, lineterminator="\n"))


def write_json(obj, path):
    """Write JSON with sorted keys and a trailing newline, atomically."""
    _atomic_write(path, lambda fh: fh.write(json.dumps(obj, indent=2, sort_keys=True) + "\n"))


def write_text(text, path):
    """Write text atomically."""
    _atomic_write(path, lambda fh: fh.write(text))


def sha256(path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
