"""A lighting scenario: where the people are, how bright and how long, and the fleet to do it.

A scenario is a JSON file (``docs/design.md#scenario``); its users may also come from a CSV file
with the header ``id,x,y,level,duration_s``. Everything is validated here, once, so the rest of the
planner works on plain frozen dataclasses it can trust. A bad field raises :class:`ScenarioError`
with one line that names the file, the field and the offending value.

JSON keys (all but ``users`` optional; any other key is an error)::

    name       str      scene name, default: the file's stem
    base       {x, y}   takeoff point in local metres (x east, y north), default (0, 0)
    origin     {lat, lon, alt}  geodetic position of the base (degrees, metres AMSL): the
                        MAVLink home; a scene point p is at enu_to_geo(origin, p − base).
                        Default 39.9929, 116.3964, 45.0
    fleet      {size, recharge_s, battery_pct, pads, firmware, spread_sigma}
               size         drones available (int ≥ 1); absent = as many as the plan needs
               pads         [{x, y}, ...] each drone's launch pad in local metres, drone k on
                            the k-th; default a grid at the base, PAD_SPACING_M apart
                            (:func:`pad_grid`); pads closer than MIN_PAD_GAP_M or beyond the
                            geofence (GEOFENCE_RADIUS_M from the base) are an error
               recharge_s   battery swap/recharge time before a landed drone flies again,
                            default 60 s
               battery_pct  charge of every drone on its first sortie, default 100 (a
                            recharged drone always starts at 100)
               firmware     "edu" (Tello EDU / RoboMaster TT: speaks the "Re" framing, so
                            the flight text's lines are `N>Re cmd`; the default) or "plain"
                            (an original Tello: plain lines), docs/tello-link.md
               spread_sigma σ of each drone's capacity and power draw about the model
                            (fraction, 0–0.3), default 0.03 (the SITL's); the plan is made
                            at a quantile of it, docs/energy.md
    model      {light, half_angle_deg, levels, levels_lx, lamp_cd, lamp_beam_deg, reserve_pct,
                speed_mps, handover_s, battery_j, lamp_w}
               light           "paper" (height bands per level) or "lux" (illuminance
                               targets, docs/lighting.md); default "lux" when the scene gives
                               levels_lx, lamp_cd, lamp_beam_deg or a user's lux, else "paper"
               half_angle_deg  effective lamp half-angle α of the paper model, default 30
               levels          {"1": [h_lo, h_hi], ...} height range per brightness level,
                               default 1: [0.8, 1.6], 2: [1.6, 2.8], 3: [2.8, 4.0] m; a partial
                               override keeps the other levels' defaults
               levels_lx       {"1": lux, ...} target illuminance per level, default
                               1: 15 (EN 1838 high-risk task), 2: 1 (escape route),
                               3: 0.5 (open area)
               lamp_cd         lamp's on-axis intensity, default 1100 cd (Lume Cube class)
               lamp_beam_deg   lamp's beam half-angle, 0 < β < 89, default 30
               position_margin_m  how far a hovering drone may be off its point (0..2 m;
                               0: none): stations hover higher, as their band allows, to
                               keep users that far inside the lit disc; absent: each
                               station's own from the Tello's error model, its route and
                               hover time (planner.position_error, docs/models.md)
               reserve_pct     margin a drone must still hold when it lands, on top of
                               the Tello's own low-battery auto-land at 10 %
                               (planner.tello.AUTO_LAND_BATTERY_PCT): default 10, so a
                               sortie ends at ≥ 20 % and never meets the auto-land
               speed_mps       transit and climb speed, 0.1..1.0 (the SDK's 10–100 cm/s),
                               default 1.0
               handover_s      how long the relief and the drone it relieves overlap on
                               station, default 5 s
               battery_j       battery energy, default 15048 J (Tello 1100 mAh × 3.8 V)
               lamp_w          lamp power, default 0.2 W (the paper's μ)
    site       {floor_lux, pads}   what the drones' downward vision (VPS) finds (docs/sitl.md)
               floor_lux    light on the floor, lux (≥ 0); absent = a lit floor. Under 300 lx
                            a Tello cannot hold position (planner.preflight warns)
               pads         [{mid, x, y}, ...] mission pads m1..m8 on the floor, local metres
    users      [{id, x, y, level, duration_s[, lux]}, ...]   (lux: the user's own target,
                        overriding its level's; the lux model only)   or
    users_csv  "path.csv"   relative to the JSON file

``load_scenario("users.csv")`` reads a bare CSV with every other setting at its default.
"""

from __future__ import annotations

import csv
import enum
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from planner.confidence import DEFAULT_SPREAD_SIGMA
from planner.energy import TELLO_TT, EnergyModel
from planner.errors import SkylampError
from planner.geo import Origin
from planner.illuminance import Lamp, max_altitude_m, required_intensity_cd
from planner.tello import AUTO_LAND_BATTERY_PCT

__all__ = [
    "DEFAULT_LEVELS_M",
    "DEFAULT_ORIGIN",
    "DEFAULT_LEVELS_LX",
    "Fleet",
    "LightModel",
    "Model",
    "Origin",
    "Scenario",
    "Site",
    "ScenarioError",
    "User",
    "load_scenario",
    "pad_grid",
    "parse_scenario",
    "with_light_model",
]

DEFAULT_LEVELS_M: dict[int, tuple[float, float]] = {1: (0.8, 1.6), 2: (1.6, 2.8), 3: (2.8, 4.0)}
# EN 1838: high-risk task area, escape route centre line, open (anti-panic) area.
DEFAULT_LEVELS_LX: dict[int, float] = {1: 15.0, 2: 1.0, 3: 0.5}
# The lux model's altitude band: the paper's lowest hover, and the height above which a
# Tello's vision positioning is no longer reliable (docs/lighting.md, docs/tello-field.md).
LUX_ALTITUDE_M = (0.8, 6.0)
LEVELS = (1, 2, 3)
TELLO_CEILING_M = 10.0  # vision positioning works up to ~10 m; the SDK's default ceiling
MIN_HEIGHT_M = 0.3  # below this a Tello's downward sensors lose the floor
CSV_COLUMNS = ("id", "x", "y", "level", "duration_s")
OPTIONAL_USER_KEYS = ("lux",)
MAX_LUX = 100_000.0  # full daylight; more is not a lighting need
# Bounds on what one scene may ask (docs/design.md#limits): a planner's memory and time grow
# with them, and nothing real lies beyond them.
MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_USERS = 100_000
MAX_COORD_M = 100_000.0  # 100 km from the base: far beyond any drone's reach
MAX_DURATION_S = 86_400.0  # a day of light per user
MAX_BATTERY_J = 1_000_000.0  # 66 Tello packs
MAX_FLEET = 10_000
MAX_TEXT = 200  # characters in a name or an id


class LightModel(enum.StrEnum):
    """How a brightness need is stated: the paper's height bands, or illuminance in lux."""

    PAPER = "paper"
    LUX = "lux"


PAD_SPACING_M = 1.25  # the 1.0 m rule plus drift; DJI's swarms: 0.75–1.4 m (docs/separation.md)
PAD_ROW = 5  # pads per row of the default grid; pad k's place never depends on the fleet size
MIN_PAD_GAP_M = 0.5  # two Tellos (0.1 m frame + props) side by side with room to spare
GEOFENCE_RADIUS_M = 30.0  # the bridge's default GF_MAX_HOR_DIST from home
GEOFENCE_HEIGHT_M = 8.0  # the bridge's default GF_MAX_VER_DIST above home


def pad_grid(
    base: tuple[float, float], n: int, spacing_m: float = PAD_SPACING_M
) -> tuple[tuple[float, float], ...]:
    """The default pads: rows of :data:`PAD_ROW` east of the base, the rows stepping south.

    Pad 1 is the base itself, so a one-drone scene flies exactly as before pads existed.
    """
    bx, by = base
    return tuple(
        (bx + (k % PAD_ROW) * spacing_m, by - (k // PAD_ROW) * spacing_m) for k in range(n)
    )


class ScenarioError(SkylampError):
    """A scenario file or field that cannot be planned, named with its value."""


DEFAULT_ORIGIN = Origin(39.9929, 116.3964, 45.0)


@dataclass(frozen=True)
class User:
    """One person (or group) to light: local position in metres, level 1 (brightest) to 3."""

    id: str
    x_m: float
    y_m: float
    level: int
    duration_s: float
    lux: float | None = None


class Firmware(enum.Enum):
    """Which Tello firmware the fleet runs: whether it speaks the "Re" sequence framing."""

    EDU = "edu"  # Tello EDU / RoboMaster TT
    PLAIN = "plain"  # the original Tello

    @property
    def speaks_re(self) -> bool:
        return self is Firmware.EDU


@dataclass(frozen=True)
class Fleet:
    """The drones: how many (``None`` = as many as needed), swap time, first-sortie charge."""

    size: int | None = None
    recharge_s: float = 60.0
    battery_pct: float = 100.0
    pads: tuple[tuple[float, float], ...] = ()  # given pads; () = the default grid
    firmware: Firmware = Firmware.EDU
    # σ of each drone's battery capacity and power draw about the model, as a fraction (the
    # SITL's calibration by default): the plan is made at a quantile of it (docs/energy.md).
    spread_sigma: float = DEFAULT_SPREAD_SIGMA


@dataclass(frozen=True)
class Model:
    """The planner's physical assumptions; each field carries its unit."""

    half_angle_deg: float = 30.0
    levels_m: Mapping[int, tuple[float, float]] = field(
        default_factory=lambda: dict(DEFAULT_LEVELS_M)
    )
    reserve_pct: float = 10.0
    speed_mps: float = 1.0
    handover_s: float = 5.0
    energy: EnergyModel = TELLO_TT
    light: LightModel = LightModel.PAPER
    lamp: Lamp = Lamp()
    levels_lx: Mapping[int, float] = field(default_factory=lambda: dict(DEFAULT_LEVELS_LX))
    # How far a hovering drone may be off its point (field conditions: docs/tello-field.md);
    # each station hovers high enough, as its band allows, to keep its farthest user this far
    # inside its disc. None: each station's own, from planner.position_error's error model.
    position_margin_m: float | None = None

    @property
    def tan_alpha(self) -> float:
        """Tangent of the lit disc's half-angle under the active light model."""
        if self.light is LightModel.LUX:
            return self.lamp.cover_tan
        return math.tan(math.radians(self.half_angle_deg))

    def target_lx(self, user: User) -> float:
        """The illuminance ``user`` asks for: its own, or its level's."""
        return user.lux if user.lux is not None else self.levels_lx[user.level]

    def user_range_m(self, user: User) -> tuple[float, float]:
        """The altitudes from which a station may light ``user``.

        The paper: its level's band. Lux: from the lowest hover up to the height where the
        lamp's disc still gives the user's target at its edge (planner.illuminance).
        """
        if self.light is LightModel.PAPER:
            return self.levels_m[user.level]
        lo, hi = LUX_ALTITUDE_M
        return lo, min(hi, max_altitude_m(self.lamp, self.target_lx(user)))

    @property
    def min_landing_pct(self) -> float:
        """Battery a sortie must still have when it lands: the auto-land level + reserve."""
        return AUTO_LAND_BATTERY_PCT + self.reserve_pct

    def level_range_m(self, level: int) -> tuple[float, float]:
        return self.levels_m[level]


@dataclass(frozen=True)
class Site:
    """What the drones' downward vision meets: floor light (None: a lit floor) and mission
    pads ``(mid, x_m, y_m)`` on the floor."""

    floor_lux: float | None = None
    pads: tuple[tuple[int, float, float], ...] = ()


@dataclass(frozen=True)
class Scenario:
    """A validated scene: users, base and geodetic origin, fleet and model."""

    name: str
    users: tuple[User, ...]
    base: tuple[float, float] = (0.0, 0.0)
    origin: Origin = DEFAULT_ORIGIN
    fleet: Fleet = Fleet()
    model: Model = Model()
    site: Site = Site()

    def pads_for(self, n: int) -> tuple[tuple[float, float], ...]:
        """The pads of drones 1..n: the scenario's own, then default grid places that keep
        :data:`PAD_SPACING_M` from every pad already taken (the SITL may start more drones
        than the fleet lists, one per sortie)."""
        pads = list(self.fleet.pads[:n])
        k = 0
        while len(pads) < n:
            cand = pad_grid(self.base, k + 1)[k]
            k += 1
            if all(math.dist(cand, p) >= PAD_SPACING_M - 1e-9 for p in pads):
                pads.append(cand)
        return tuple(pads)

    def pad(self, uav: int) -> tuple[float, float]:
        """Drone ``uav``'s (1-based) launch and landing pad."""
        return self.pads_for(uav)[uav - 1]

    def user(self, user_id: str) -> User:
        for u in self.users:
            if u.id == user_id:
                return u
        raise KeyError(user_id)


# --- validation helpers: each names the field and the value ---------------------------------


class _Where:
    """Prefix for messages: the file and the path of the field inside it."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, fld: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {fld}: {message}")


def _number(where: _Where, fld: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise where.fail(fld, f"{_short(value)} is not a number")
    try:
        v = float(value)
    except OverflowError:  # an integer with hundreds of digits
        raise where.fail(fld, f"{_short(value)} is too large") from None
    if not math.isfinite(v):
        raise where.fail(fld, f"{_short(value)} is not a finite number")
    return v


def _coord(where: _Where, fld: str, value: Any) -> float:
    """A position in local metres, within MAX_COORD_M of the base."""
    v = _number(where, fld, value)
    if abs(v) > MAX_COORD_M:
        raise where.fail(fld, f"{_short(value)} m is beyond ±{MAX_COORD_M:,.0f} m")
    return v


def _text(where: _Where, fld: str, value: Any) -> str:
    """A name or id: a non-empty string of printable characters, at most MAX_TEXT long."""
    if not isinstance(value, str) or not value.strip():
        raise where.fail(fld, f"{_short(value)} is not a non-empty string")
    if len(value) > MAX_TEXT:
        raise where.fail(fld, f"longer than {MAX_TEXT} characters")
    if any(not ch.isprintable() for ch in value):
        raise where.fail(fld, f"{_short(value)} contains a control character")
    return value.strip()


def _ranged(
    where: _Where,
    fld: str,
    value: Any,
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
) -> float:
    v = _number(where, fld, value)
    if lo is not None and (v < lo or (lo_open and v <= lo)):
        op = ">" if lo_open else "≥"
        raise where.fail(fld, f"{_short(value)} must be {op} {lo:g}")
    if hi is not None and v > hi:
        raise where.fail(fld, f"{_short(value)} must be ≤ {hi:g}")
    return v


def _object(where: _Where, fld: str, value: Any, allowed: tuple[str, ...]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise where.fail(fld, f"{_short(value)} is not an object")
    for key in value:
        if key not in allowed:
            raise where.fail(
                f"{fld}.{key}" if fld else key,
                f"unknown key (allowed: {', '.join(allowed)})",
            )
    return value


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _level(where: _Where, fld: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise where.fail(fld, f"{_short(value)} is not one of 1, 2, 3")
    if isinstance(value, float) and (not math.isfinite(value) or not value.is_integer()):
        raise where.fail(fld, f"{_short(value)} is not one of 1, 2, 3")
    if value not in LEVELS:
        raise where.fail(fld, f"{_short(value)} is not one of 1, 2, 3")
    return int(value)


def _user(where: _Where, fld: str, raw: Any) -> User:
    obj = _object(where, fld, raw, CSV_COLUMNS + OPTIONAL_USER_KEYS)
    for key in CSV_COLUMNS:
        if key not in obj:
            raise where.fail(f"{fld}.{key}", "missing")
    return User(
        id=_text(where, f"{fld}.id", obj["id"]),
        x_m=_coord(where, f"{fld}.x", obj["x"]),
        y_m=_coord(where, f"{fld}.y", obj["y"]),
        level=_level(where, f"{fld}.level", obj["level"]),
        duration_s=_ranged(
            where, f"{fld}.duration_s", obj["duration_s"], 0.0, MAX_DURATION_S, lo_open=True
        ),
        lux=(
            _ranged(where, f"{fld}.lux", obj["lux"], 0.0, MAX_LUX, lo_open=True)
            if obj.get("lux") is not None
            else None
        ),
    )


def _parse_csv_value(text: str) -> Any:
    """A CSV cell as JSON would have it: int, float or the text itself."""
    t = text.strip()
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            continue
    return t


def safe_file_name(name: str, default: str = "scene") -> str:
    """``name`` as one harmless path component: letters, digits, ``.``, ``_`` and ``-`` only,
    no leading dot (so never ``.`` or ``..``), at most 80 characters. A scenario's name picks
    its output folder; ``"/some/dir"``, ``"../x"`` and ``"a/b/c"`` must not leave ``out/``."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "-", name).strip("-.")[:80].strip("-.")
    return cleaned or default


def _beside(where: _Where, base_dir: Path, name: str) -> Path:
    """``users_csv`` resolved in the scenario's folder; anything outside it (an absolute
    path, ``..``, a symbolic link out) refused without reading it, so no error line can
    show another file's content."""
    folder = base_dir.resolve()
    path = (folder / name).resolve()
    if not path.is_relative_to(folder) or path == folder:
        raise where.fail("users_csv", f"{name!r} is outside the scenario's folder (refused)")
    return path


def _read_text(where: _Where, path: Path, fld: str) -> str:
    """A bounded read of a text file: UTF-8 (a BOM allowed), or UTF-16 with its BOM."""
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise where.fail(fld, "not found") from None
    except OSError as exc:
        raise where.fail(fld, f"cannot read ({exc.strerror})") from None
    if len(raw) > MAX_FILE_BYTES:
        raise where.fail(fld, f"larger than {MAX_FILE_BYTES // (1024 * 1024)} MB (the limit)")
    encoding = "utf-16" if raw[:2] in (b"\xff\xfe", b"\xfe\xff") else "utf-8-sig"
    try:
        return raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise where.fail(
            fld, f"not {encoding.removesuffix('-sig').upper()} text (byte {exc.start})"
        ) from None


def _users_from_csv(path: Path) -> list[User]:
    where = _Where(str(path))
    text = _read_text(where, path, "users_csv")
    try:
        rows = [r for r in csv.reader(text.splitlines()) if any(c.strip() for c in r)]
    except csv.Error as exc:  # a field over the csv module's 128 KB limit, a NUL byte
        raise where.fail("users_csv", f"not a CSV file ({exc})") from None
    if len(rows) > MAX_USERS + 1:
        raise where.fail("users_csv", f"more than {MAX_USERS:,} users (the limit)")
    if not rows:
        raise where.fail("header", "empty file (expected id,x,y,level,duration_s)")
    header = tuple(c.strip() for c in rows[0])
    extra = set(header) - set(CSV_COLUMNS)
    if (
        sorted(set(header) - extra) != sorted(CSV_COLUMNS)
        or len(set(header)) != len(header)
        or (extra - set(OPTIONAL_USER_KEYS))
    ):
        raise where.fail("header", f"{','.join(header)!r} is not id,x,y,level,duration_s[,lux]")
    users: list[User] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise where.fail(f"line {lineno}", f"{len(row)} columns, expected {len(header)}")
        raw: dict[str, Any] = {k: _parse_csv_value(v) for k, v in zip(header, row, strict=True)}
        raw["id"] = row[header.index("id")].strip()
        if raw.get("lux") == "":
            raw["lux"] = None  # an empty lux cell: the level's target
        users.append(_user(where, f"line {lineno}", raw))
    return users


def _model(where: _Where, raw: Any) -> Model:
    keys = (
        "light",
        "position_margin_m",
        "half_angle_deg",
        "levels_lx",
        "lamp_cd",
        "lamp_beam_deg",
        "levels",
        "reserve_pct",
        "speed_mps",
        "handover_s",
        "battery_j",
        "lamp_w",
    )
    obj = _object(where, "model", raw, keys)
    half = _ranged(
        where, "model.half_angle_deg", obj.get("half_angle_deg", 30.0), 0.0, 80.0, lo_open=True
    )
    levels = dict(DEFAULT_LEVELS_M)
    if "levels" in obj:
        lv = _object(where, "model.levels", obj["levels"], tuple(str(v) for v in LEVELS))
        for key, pair in lv.items():
            fld = f"model.levels.{key}"
            if not isinstance(pair, list | tuple) or len(pair) != 2:
                raise where.fail(fld, f"{_short(pair)} is not a pair [h_lo, h_hi]")
            lo = _ranged(where, f"{fld}[0]", pair[0], MIN_HEIGHT_M, TELLO_CEILING_M)
            hi = _ranged(where, f"{fld}[1]", pair[1], MIN_HEIGHT_M, TELLO_CEILING_M)
            if lo > hi:
                raise where.fail(fld, f"{list(pair)!r}: h_lo is above h_hi")
            levels[int(key)] = (lo, hi)
    reserve = obj.get("reserve_pct", 10.0)
    reserve_pct = _ranged(where, "model.reserve_pct", reserve, 0.0, 80.0)
    speed = _ranged(where, "model.speed_mps", obj.get("speed_mps", 1.0), 0.1, 1.0)
    handover = _ranged(where, "model.handover_s", obj.get("handover_s", 5.0), 0.0, 120.0)
    battery = _ranged(
        where,
        "model.battery_j",
        obj.get("battery_j", TELLO_TT.battery_j),
        0.0,
        MAX_BATTERY_J,
        lo_open=True,
    )
    lamp = _ranged(where, "model.lamp_w", obj.get("lamp_w", TELLO_TT.lamp_w), 0.0, 50.0)
    energy = EnergyModel(battery_j=battery, lamp_w=lamp)
    levels_lx = dict(DEFAULT_LEVELS_LX)
    if "levels_lx" in obj:
        lv = _object(where, "model.levels_lx", obj["levels_lx"], tuple(str(v) for v in LEVELS))
        for key, value in lv.items():
            levels_lx[int(key)] = _ranged(
                where, f"model.levels_lx.{key}", value, 0.0, MAX_LUX, lo_open=True
            )
    beam = obj.get("lamp_beam_deg", Lamp.beam_half_angle_deg)
    if not (isinstance(beam, int | float) and not isinstance(beam, bool) and 0.0 < beam < 89.0):
        raise where.fail("model.lamp_beam_deg", f"{_short(beam)} is not an angle in (0°, 89°)")
    cd = _ranged(
        where, "model.lamp_cd", obj.get("lamp_cd", Lamp.intensity_cd), 0.0, 1e7, lo_open=True
    )
    light = _light(where, obj)
    return Model(
        half,
        levels,
        reserve_pct,
        speed,
        handover,
        energy,
        light=light,
        lamp=Lamp(cd, float(beam)),
        levels_lx=levels_lx,
        position_margin_m=None
        if obj.get("position_margin_m") is None
        else _ranged(where, "model.position_margin_m", obj["position_margin_m"], 0.0, 2.0),
    )


_LUX_KEYS = ("levels_lx", "lamp_cd", "lamp_beam_deg")


def _light(where: _Where, obj: Mapping[str, Any]) -> LightModel:
    if "light" not in obj:
        return LightModel.LUX if any(k in obj for k in _LUX_KEYS) else LightModel.PAPER
    try:
        return LightModel(obj["light"])
    except ValueError:
        raise where.fail("model.light", f"{_short(obj['light'])} is not paper or lux") from None


def _pads(where: _Where, raw: Any, base: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    if not isinstance(raw, list) or not raw:
        raise where.fail("fleet.pads", f"{_short(raw)} is not a non-empty list of {{x, y}}")
    pads: list[tuple[float, float]] = []
    for i, item in enumerate(raw):
        fld = f"fleet.pads[{i}]"
        obj = _object(where, fld, item, ("x", "y"))
        for key in ("x", "y"):
            if key not in obj:
                raise where.fail(f"{fld}.{key}", "missing")
        pad = (_coord(where, f"{fld}.x", obj["x"]), _coord(where, f"{fld}.y", obj["y"]))
        off = math.dist(pad, base)
        if off > GEOFENCE_RADIUS_M:
            raise where.fail(
                fld, f"({pad[0]:g}, {pad[1]:g}) is {off:.1f} m from the base, outside the "
                f"{GEOFENCE_RADIUS_M:g} m geofence"
            )  # fmt: skip
        for j, other in enumerate(pads):
            gap = math.dist(pad, other)
            if gap < MIN_PAD_GAP_M:
                raise where.fail(
                    fld, f"({pad[0]:g}, {pad[1]:g}) is {gap:.2f} m from fleet.pads[{j}]; "
                    f"pads must be ≥ {MIN_PAD_GAP_M:g} m apart"
                )  # fmt: skip
        pads.append(pad)
    return tuple(pads)


def _fleet(where: _Where, raw: Any, base: tuple[float, float] = (0.0, 0.0)) -> Fleet:
    obj = _object(
        where,
        "fleet",
        raw,
        ("size", "recharge_s", "battery_pct", "pads", "firmware", "spread_sigma"),
    )
    size: int | None = None
    if "size" in obj and obj["size"] is not None:
        s = obj["size"]
        if isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= MAX_FLEET:
            raise where.fail("fleet.size", f"{_short(s)} is not a whole number 1..{MAX_FLEET:,}")
        size = s
    recharge = _ranged(where, "fleet.recharge_s", obj.get("recharge_s", 60.0), 0.0, MAX_DURATION_S)
    battery = _ranged(where, "fleet.battery_pct", obj.get("battery_pct", 100.0), 1.0, 100.0)
    pads = _pads(where, obj["pads"], base) if "pads" in obj else ()
    if pads and size is not None and len(pads) < size:
        raise where.fail("fleet.pads", f"{len(pads)} pads for fleet.size {size}")
    names = [f.value for f in Firmware]
    firmware = obj.get("firmware", Firmware.EDU.value)
    if firmware not in names:
        raise where.fail("fleet.firmware", f"{_short(firmware)} is not one of {', '.join(names)}")
    spread = _ranged(
        where, "fleet.spread_sigma", obj.get("spread_sigma", DEFAULT_SPREAD_SIGMA), 0.0, 0.3
    )
    return Fleet(size, recharge, battery, pads, Firmware(firmware), spread)


def parse_scenario(
    data: Any, *, source: str = "scenario", base_dir: Path | None = None
) -> Scenario:
    """Validate a decoded scenario (the JSON object) and return it as a :class:`Scenario`."""
    where = _Where(source)
    keys = ("name", "base", "origin", "fleet", "model", "site", "users", "users_csv")
    obj = _object(where, "", data, keys)
    name = _text(where, "name", obj.get("name", Path(source).stem))
    base = (0.0, 0.0)
    if "base" in obj:
        b = _object(where, "base", obj["base"], ("x", "y"))
        base = (
            _coord(where, "base.x", b.get("x", 0.0)),
            _coord(where, "base.y", b.get("y", 0.0)),
        )
    origin = DEFAULT_ORIGIN
    if "origin" in obj:
        o = _object(where, "origin", obj["origin"], ("lat", "lon", "alt"))
        for key in ("lat", "lon"):
            if key not in o:
                raise where.fail(f"origin.{key}", "missing")
        origin = Origin(
            _ranged(where, "origin.lat", o["lat"], -89.0, 89.0),
            _ranged(where, "origin.lon", o["lon"], -180.0, 180.0),
            _ranged(where, "origin.alt", o.get("alt", 0.0), -500.0, 9_000.0),
        )
    fleet = _fleet(where, obj["fleet"], base) if "fleet" in obj else Fleet()
    model = _model(where, obj["model"]) if "model" in obj else Model()
    explicit_light = isinstance(obj.get("model"), dict) and "light" in obj["model"]

    if "users" in obj and "users_csv" in obj:
        raise where.fail("users_csv", "give either users or users_csv, not both")
    if "users_csv" in obj:
        csv_name = obj["users_csv"]
        if not isinstance(csv_name, str):
            raise where.fail("users_csv", f"{_short(csv_name)} is not a file name")
        users = _users_from_csv(_beside(where, base_dir or Path("."), csv_name))
    elif "users" in obj:
        raw_users = obj["users"]
        if not isinstance(raw_users, list):
            raise where.fail("users", f"{_short(raw_users)} is not a list")
        if len(raw_users) > MAX_USERS:
            raise where.fail("users", f"more than {MAX_USERS:,} users (the limit)")
        users = [_user(where, f"users[{i}]", u) for i, u in enumerate(raw_users)]
    else:
        raise where.fail("users", "missing (give users or users_csv)")
    if not explicit_light and any(u.lux is not None for u in users):
        model = replace(model, light=LightModel.LUX)  # a user's own lux asks for the lux model
    scene = _finish(where, name.strip(), users, base, origin, fleet, model)
    return replace(scene, site=_site(where, obj["site"])) if "site" in obj else scene


def _site(where: _Where, raw: Any) -> Site:
    obj = _object(where, "site", raw, ("floor_lux", "pads"))
    lux = None
    if "floor_lux" in obj:
        lux = _ranged(where, "site.floor_lux", obj["floor_lux"], 0.0, MAX_LUX)
    pads: list[tuple[int, float, float]] = []
    raw_pads = obj.get("pads", [])
    if not isinstance(raw_pads, list):
        raise where.fail("site.pads", f"{_short(raw_pads)} is not a list of {{mid, x, y}}")
    for i, p in enumerate(raw_pads):
        fld = f"site.pads[{i}]"
        po = _object(where, fld, p, ("mid", "x", "y"))
        mid = po.get("mid")
        if isinstance(mid, bool) or not isinstance(mid, int) or not 1 <= mid <= 8:
            raise where.fail(f"{fld}.mid", f"{_short(mid)} is not a pad number 1..8")
        if any(q[0] == mid for q in pads):
            raise where.fail(f"{fld}.mid", f"pad m{mid} given twice")
        for key in ("x", "y"):
            if key not in po:
                raise where.fail(f"{fld}.{key}", "missing")
        pads.append((mid, _coord(where, f"{fld}.x", po["x"]), _coord(where, f"{fld}.y", po["y"])))
    return Site(lux, tuple(pads))


def _finish(
    where: _Where,
    name: str,
    users: list[User],
    base: tuple[float, float],
    origin: Origin,
    fleet: Fleet,
    model: Model,
) -> Scenario:
    if not users:
        raise where.fail("users", "no users to light")
    seen: set[str] = set()
    for u in users:
        if u.id in seen:
            raise where.fail("users", f"duplicate id {u.id!r}")
        seen.add(u.id)
    if model.light is LightModel.LUX:
        _check_reachable(where, users, model)
    return Scenario(name, tuple(users), base, origin, fleet, model)


def _check_reachable(where: _Where, users: list[User], model: Model) -> None:
    """Every lux target must be reachable from the lowest hover, or the scene is refused."""
    lo = LUX_ALTITUDE_M[0]
    cos3 = math.cos(math.radians(model.lamp.cover_half_angle_deg)) ** 3
    for u in users:
        target = model.target_lx(u)
        if max_altitude_m(model.lamp, target) < lo:
            need = required_intensity_cd(target, lo) / cos3
            raise where.fail(
                f"user {u.id!r}",
                f"{target:g} lx is out of reach: the lowest hover ({lo:g} m) needs a lamp of "
                f"at least {need:,.0f} cd (model.lamp_cd is {model.lamp.intensity_cd:,.0f})",
            )


def with_light_model(scenario: Scenario, light: LightModel) -> Scenario:
    """The scene planned under another light model (``skylamp plan --model``)."""
    if scenario.model.light is light:
        return scenario
    model = replace(scenario.model, light=light)
    if light is LightModel.LUX:
        _check_reachable(_Where(scenario.name), list(scenario.users), model)
    return replace(scenario, model=model)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario: a ``.json`` file, or a bare ``.csv`` of users."""
    p = Path(path)
    where = _Where(str(p))
    if p.suffix.lower() == ".csv":
        if not p.is_file():
            raise where.fail("file", "not found")
        return _finish(
            where, p.stem, _users_from_csv(p), (0.0, 0.0), DEFAULT_ORIGIN, Fleet(), Model()
        )
    text = _read_text(where, p, "file")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise where.fail(f"line {exc.lineno}", f"invalid JSON ({exc.msg})") from None
    except RecursionError:
        raise where.fail("file", "JSON nested too deep") from None
    except ValueError as exc:  # an integer beyond Python's digit limit
        raise where.fail("file", f"invalid JSON ({str(exc).split(';')[0]})") from None
    return parse_scenario(data, source=str(p), base_dir=p.parent)
