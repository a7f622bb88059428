"""One experiment, described by a TOML file: site, date, reference field, record files, fit choices.

Every notebook and command takes its experiment from here, so the whole book can be
rendered on someone else's data: ``PROJMAG_EXPERIMENT=my.toml make book``. The default is
the shipped simulated experiment, ``data/experiment.toml``.
"""

import json
import os
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from projmag import geomag, io, simulate

ENV_VAR = "PROJMAG_EXPERIMENT"
SHIPPED = Path(__file__).resolve().parents[2] / "data" / "experiment.toml"
#: Allowed keys per table, with their defaults (None: required).
KEYS = {
    "site": {"lat_deg": None, "lon_deg": None, "alt_m": None, "date": None},
    "reference": {"field": "igrf", "total_nT": None, "inclination_deg": None,
                  "declination_deg": None},
    "files": {"thermal_chamber": None, "turntable": None, "flight": "", "truth": ""},
    "calibration": {"reference_temperature_C": 20.0, "temperature_degree": 2,
                    "ellipsoid_method": "paper"},
    "description": {"title": "", "notes": ""},
}
REFERENCE_CHOICES = ("igrf", "paper-table2", "explicit")


@dataclass(frozen=True)
class Experiment:
    """The loaded records and settings of one experiment."""

    path: Path
    settings: dict
    reference: geomag.ReferenceField
    thermal_chamber: pd.DataFrame
    turntable: pd.DataFrame
    flight: pd.DataFrame | None = None
    truth: dict | None = field(default=None, repr=False)

    @property
    def calibration_settings(self) -> dict:
        return self.settings["calibration"]


def default_path() -> Path:
    """The experiment file named by ``$PROJMAG_EXPERIMENT``, else the shipped one."""
    return Path(os.environ.get(ENV_VAR) or SHIPPED)


def read_settings(path) -> dict:
    """Parse and check an experiment TOML: unknown tables or keys and missing keys raise."""
    path = Path(path)
    if not path.is_file():
        raise io.InputError(f"{path}: experiment file not found")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise io.InputError(f"{path}: not valid TOML ({exc})") from None
    unknown = set(raw) - set(KEYS)
    if unknown:
        raise io.InputError(f"{path}: unknown table(s) {sorted(unknown)}; allowed: {list(KEYS)}")
    settings = {}
    for table, allowed in KEYS.items():
        given = raw.get(table, {})
        extra = set(given) - set(allowed)
        if extra:
            raise io.InputError(
                f"{path}: [{table}] has unknown key(s) {sorted(extra)}; allowed: {list(allowed)}"
            )
        merged = {**allowed, **given}
        settings[table] = merged
    ref = settings["reference"]
    if ref["field"] not in REFERENCE_CHOICES:
        raise io.InputError(
            f"{path}: [reference] field = {ref['field']!r}; expected one of {REFERENCE_CHOICES}"
        )
    required = [f"[site] {k}" for k, v in settings["site"].items() if v is None]
    required += [f"[files] {k}" for k in ("thermal_chamber", "turntable")
                 if settings["files"][k] is None]
    if ref["field"] == "explicit":
        required += [f"[reference] {k}" for k in ("total_nT", "inclination_deg",
                                                  "declination_deg") if ref[k] is None]
    if required:
        raise io.InputError(f"{path}: missing required key(s) {required}")
    return settings


def reference_for(settings) -> geomag.ReferenceField:
    """The reference field the settings ask for (IGRF-13, the printed Table 2, or explicit)."""
    ref, site = settings["reference"], settings["site"]
    if ref["field"] == "paper-table2":
        return geomag.field_from_elements(**simulate.PAPER_TABLE2)
    if ref["field"] == "explicit":
        return geomag.field_from_elements(ref["total_nT"], ref["inclination_deg"],
                                          ref["declination_deg"], source="explicit")
    with warnings.catch_warnings():
        warnings.simplefilter("always", geomag.IGRFExtrapolationWarning)
        return geomag.reference_field(site["lat_deg"], site["lon_deg"], site["alt_m"],
                                      site["date"])


def load(path=None) -> Experiment:
    """Load an experiment (default: :func:`default_path`), validating every file."""
    path = Path(path) if path is not None else default_path()
    settings = read_settings(path)
    folder = path.parent
    files = settings["files"]
    flight = io.read_record(folder / files["flight"], "flight") if files["flight"] else None
    truth = None
    if files["truth"]:
        truth = json.loads((folder / files["truth"]).read_text(encoding="utf-8"))
    return Experiment(
        path=path,
        settings=settings,
        reference=reference_for(settings),
        thermal_chamber=io.read_record(folder / files["thermal_chamber"], "thermal_chamber"),
        turntable=io.read_record(folder / files["turntable"], "turntable"),
        flight=flight,
        truth=truth,
    )


def _toml_value(value):
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"cannot write {value!r} to an experiment file")
    return repr(value)


def to_toml(settings, header="") -> str:
    """Experiment settings as TOML text (the keys of :data:`KEYS`; unset keys left out)."""
    lines = [f"# {line}" for line in header.splitlines()]
    for table, allowed in KEYS.items():
        given = settings.get(table, {})
        values = {k: v for k, v in given.items() if k in allowed and v is not None}
        if values:
            lines += ["", f"[{table}]"] + [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def simulated_settings(config: simulate.SimulationConfig, seed: int) -> dict:
    """The experiment file that describes a simulated experiment written by the CLI."""
    return {
        "description": {"title": f"Simulated reproduction of Yin, Guan & Liu (2021), seed {seed}",
                        "notes": "Written by `projmag simulate`; truth.json holds every true "
                                 "parameter."},
        "site": {"lat_deg": config.lat_deg, "lon_deg": config.lon_deg, "alt_m": config.alt_m,
                 "date": config.date},
        "reference": {"field": config.reference},
        "files": {"thermal_chamber": "thermal_chamber.csv", "turntable": "turntable.csv",
                  "flight": "flight.csv", "truth": "truth.json"},
        "calibration": {"reference_temperature_C": config.T0_C, "temperature_degree": 2,
                        "ellipsoid_method": "paper"},
    }
