"""``mission.toml``: a mission's vehicle and options (CONTRACT.md §3), parsed and validated.

Defaults (used where the key is absent) follow the thesis: GPS lag 2 s (Sec. 4.3.9), elevation
filter 5 s, cone index 4137 kPa (paved road, 600 psi), VTI fine-grained motion resistance,
HDOP limit 2.5, no drawbar, standard atmosphere (15 °C, 101.325 kPa).
"""
from __future__ import annotations

import datetime as dt
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mobility.errors import InputError
from mobility.resistance import MR_MODELS
from mobility.vehicles import Vehicle, load_vehicle

ID_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
STEP_CONVENTIONS = ("thesis", "fastsim")

KNOWN_KEYS = {
    "vehicle", "site", "date", "gps_lag_s", "elevation_filter_s", "ci_kpa", "motion_resistance",
    "hdop_max", "drawbar_n", "drawbar_angle_deg", "atmosphere", "can", "step", "soil", "min_sats", "allow_no_checksum",
    "gap_split_s", "duty_bins_kw", "notes", "description",
}


def check_id(value: str, what: str = "id") -> str:
    """Validate a vehicle or mission id (CONTRACT §3): ``[A-Za-z0-9][A-Za-z0-9_-]{0,63}``."""
    if not isinstance(value, str) or not ID_RE.match(value):
        raise InputError(None, f"invalid {what} {value!r}: must match [A-Za-z0-9][A-Za-z0-9_-]{{0,63}}")
    return value


def partition_key(vehicle_id: str, mission_id: str) -> str:
    return f"{check_id(vehicle_id, 'vehicle_id')}.{check_id(mission_id, 'mission_id')}"


def split_partition_key(key: str) -> tuple[str, str]:
    """``<vehicle_id>.<mission_id>`` -> (vehicle_id, mission_id), both validated."""
    if not isinstance(key, str) or key.count(".") != 1:
        raise InputError(None, f"invalid partition key {key!r}: expected <vehicle_id>.<mission_id>")
    v, m = key.split(".")
    return check_id(v, "vehicle_id"), check_id(m, "mission_id")


@dataclass(frozen=True)
class Atmosphere:
    pressure_kpa: float = 101.325
    temperature_c: float = 15.0
    air_density_kg_m3: float | None = None  # given directly instead of P, T


@dataclass(frozen=True)
class MissionConfig:
    vehicle: Vehicle
    vehicle_ref: str
    site: str | None = None
    date: dt.date | None = None
    gps_lag_s: float | None = 2.0  # None = "auto"
    elevation_filter_s: float = 5.0
    ci_kpa: float = 4137.0
    soil: str = "fine"
    motion_resistance: str = "vti-fine"
    hdop_max: float = 2.5
    min_sats: int = 4
    drawbar_n: float = 0.0
    drawbar_angle_deg: float = 0.0  # Eq. 18: angle of the drawbar load to the vehicle's axis
    atmosphere: Atmosphere = field(default_factory=Atmosphere)
    can: dict[str, Any] = field(default_factory=dict)
    step: str = "thesis"
    allow_no_checksum: bool = False
    gap_split_s: float = 5.0
    raw: dict[str, Any] = field(default_factory=dict)


def _float(src, d, key, default, positive=False):
    if key not in d:
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise InputError(src, f"'{key}' must be a number, got {v!r}")
    if positive and v <= 0:
        raise InputError(src, f"'{key}' must be > 0, got {v}")
    return float(v)


def parse_mission(d: dict[str, Any], src: str = "mission.toml") -> MissionConfig:
    """Validate a parsed mission.toml table."""
    unknown = sorted(set(d) - KNOWN_KEYS)
    if unknown:
        raise InputError(src, f"unknown key(s) {unknown}; known keys: {sorted(KNOWN_KEYS)}")
    if "vehicle" not in d:
        raise InputError(src, "missing required key 'vehicle' (a catalog name or a [vehicle] table)")
    vref = d["vehicle"]
    try:
        vehicle = load_vehicle(vref, src)
    except InputError as e:
        raise InputError(src, e.message) from None
    date = d.get("date")
    if isinstance(date, str):
        try:
            date = dt.date.fromisoformat(date)
        except ValueError:
            raise InputError(src, f"'date' must be YYYY-MM-DD, got {date!r}") from None
    elif isinstance(date, dt.datetime):
        date = date.date()
    elif date is not None and not isinstance(date, dt.date):
        raise InputError(src, f"'date' must be YYYY-MM-DD, got {date!r}")
    lag = d.get("gps_lag_s", 2.0)
    if lag == "auto":
        lag = None
    elif isinstance(lag, bool) or not isinstance(lag, int | float):
        raise InputError(src, f"'gps_lag_s' must be a number of seconds or \"auto\", got {lag!r}")
    mr = d.get("motion_resistance", "vti-fine")
    if mr not in MR_MODELS:
        raise InputError(src, f"'motion_resistance' must be one of {tuple(MR_MODELS)}, got {mr!r}")
    step = d.get("step", "thesis")
    if step not in STEP_CONVENTIONS:
        raise InputError(src, f"'step' must be one of {STEP_CONVENTIONS}, got {step!r}")
    soil = d.get("soil", "fine")
    if soil not in ("fine", "coarse"):
        raise InputError(src, f"'soil' must be \"fine\" or \"coarse\", got {soil!r}")
    atm = d.get("atmosphere", {}) or {}
    if not isinstance(atm, dict):
        raise InputError(src, "'atmosphere' must be a table")
    atmosphere = Atmosphere(
        pressure_kpa=_float(src, atm, "pressure_kpa", 101.325, positive=True),
        temperature_c=_float(src, atm, "temperature_c", 15.0),
        air_density_kg_m3=_float(src, atm, "air_density_kg_m3", None, positive=True),
    )
    can = d.get("can", {}) or {}
    if not isinstance(can, dict):
        raise InputError(src, "'can' must be a table")
    drawbar = d.get("drawbar_n", 0.0)
    if isinstance(drawbar, str):  # a CAN signal "Message.Signal" giving the drawbar load in N
        if "drawbar_n" in can and can["drawbar_n"] != drawbar:
            raise InputError(src, "'drawbar_n' names a CAN signal and [can] drawbar_n names another")
        can = {**can, "drawbar_n": drawbar}
        d = {**d, "drawbar_n": 0.0}
    site = d.get("site")
    if site is not None and not isinstance(site, str):
        raise InputError(src, f"'site' must be a string, got {site!r}")
    return MissionConfig(
        vehicle=vehicle,
        vehicle_ref=vref if isinstance(vref, str) else str(vref.get("base", vref.get("id", "inline"))),
        site=site,
        date=date,
        gps_lag_s=None if lag is None else float(lag),
        elevation_filter_s=_float(src, d, "elevation_filter_s", 5.0, positive=True),
        ci_kpa=_float(src, d, "ci_kpa", 4137.0, positive=True),
        soil=soil,
        motion_resistance=mr,
        hdop_max=_float(src, d, "hdop_max", 2.5, positive=True),
        min_sats=int(_float(src, d, "min_sats", 4)),
        drawbar_n=_float(src, d, "drawbar_n", 0.0),
        drawbar_angle_deg=_float(src, d, "drawbar_angle_deg", 0.0),
        atmosphere=atmosphere,
        can=can,
        step=step,
        allow_no_checksum=bool(d.get("allow_no_checksum", False)),
        gap_split_s=_float(src, d, "gap_split_s", 5.0, positive=True),
        raw=d,
    )


def load_mission(path: str | Path) -> MissionConfig:
    """Read and validate a ``mission.toml`` file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(p, "mission.toml not found (every mission folder needs one)")
    try:
        d = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise InputError(p, f"malformed TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise InputError(p, f"not UTF-8 text: {e}") from None
    return parse_mission(d, str(p))
