"""Gains of the baselines: the paper's defaults, the observer gain design, and the tuned files.

`ControllerGains` (Eqs. 25 and 28) and `PAPER_L` (Eq. 32) are the hand-chosen gains; `design_gain`
places the observer's error-decay rates instead. The tuned gains are the JSON files in
`baselines/tuned/`, written by `baselines.tune`:

    tuned = load_tuned_gains("dobc")              # baselines/tuned/dobc.json
    tuned.gains                                   # a ControllerGains
    tuned.observer_gain(params)                   # L (6, 16) for the DOBC observer, or None

A gains file is data from outside the code (a study's output, possibly edited by hand), so every
field the controllers use is checked on loading and a bad one is refused with a `GainsFileError`
that names it (`gains.kp3_passive[1]`, `observer.bandwidth`, ...). The other fields (the study's
command, budget, metrics, versions) are a record for people and are not checked.

File layout (JSON object):
    format: "uav-payload-env controller gains", version: 1
    base: "dobc" or "reference": the controller the gains were tuned for
    gains: the fields of ControllerGains (lists of 4 or 2 numbers, max_tilt in rad)
    observer: {"design": "paper"} (Eq. 32's L), {"design": "bandwidth", "bandwidth": [6 rates,
        rad/s]} (`design_gain`), or null (Reference: no observer)
    study, best, default, validation, versions: the record of how the gains were found
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from uav_payload_env.io import atomic_write_text
from uav_payload_env.linearize import linearize
from uav_payload_env.params import UAVParams
from uav_payload_env.state import N_DIST, N_STATE

__all__ = [
    "FORMAT",
    "PAPER_L",
    "TUNED_DIR",
    "ControllerGains",
    "GainsFileError",
    "ObserverDesign",
    "TunedGains",
    "design_gain",
    "gains_to_dict",
    "load_tuned_gains",
    "tuned_gains_path",
]


@dataclass(frozen=True)
class ControllerGains:
    """Gains of Eqs. 25 and 28: eta = K1 tanh(K2 e) + K3 tanh(K4 e_dot) per channel.

    The small-signal PD gains are K1 K2 and K3 K4; K1 and K3 bound the commanded acceleration.
    Active channels (z, phi, theta, psi): z at omega_n = 2.5 rad/s, zeta = 1 (kp 6.25, kd 5, each
    term bounded at 6 m/s^2); attitude at omega_n = 12 rad/s, zeta = 0.9 (kp 144, kd 21.6), fast
    against the position loop. Passive (x, y): omega_n = 1.0 rad/s, zeta = 1 (kp 1, kd 2), well
    below the payload swing mode sqrt(g (m + m_p) / (m l)) = 2.4 rad/s so the position loop does
    not excite it, with each term bounded at 3 m/s^2 (about 17 deg of tilt).
    """

    kp1_active: tuple = (6.0, 60.0, 60.0, 30.0)
    kp2_active: tuple = (6.25 / 6.0, 144.0 / 60.0, 144.0 / 60.0, 36.0 / 30.0)
    kd1_active: tuple = (6.0, 60.0, 60.0, 30.0)
    kd2_active: tuple = (5.0 / 6.0, 21.6 / 60.0, 21.6 / 60.0, 12.0 / 30.0)
    kp3_passive: tuple = (3.0, 3.0)
    kp4_passive: tuple = (1.0 / 3.0, 1.0 / 3.0)
    kd3_passive: tuple = (3.0, 3.0)
    kd4_passive: tuple = (2.0 / 3.0, 2.0 / 3.0)
    max_tilt: float = math.radians(35.0)

    def __post_init__(self) -> None:
        for name in ("kp1_active", "kp2_active", "kd1_active", "kd2_active"):
            self._check(name, 4)
        for name in ("kp3_passive", "kp4_passive", "kd3_passive", "kd4_passive"):
            self._check(name, 2)
        if not (0 < self.max_tilt < math.pi / 2):
            raise ValueError(f"max_tilt must be in (0, pi/2) rad, got {self.max_tilt!r}")

    def _check(self, name: str, n: int) -> None:
        values = tuple(float(v) for v in getattr(self, name))
        if len(values) != n or not all(0 < v < math.inf for v in values):
            raise ValueError(f"ControllerGains.{name} must be {n} positive finite numbers, got {getattr(self, name)!r}")
        object.__setattr__(self, name, values)


# Eq. 32: only the velocity columns (x_dot, y_dot, z_dot, alpha_dot, beta_dot) are non-zero.
PAPER_L = np.zeros((N_DIST, N_STATE))
PAPER_L[:, [8, 9, 10, 14, 15]] = np.array(
    [
        [15.0, 7.0, 3.0, 3.0, 1.0],
        [10.0, 15.0, 20.0, 5.0, 2.0],
        [-7.0, 12.0, 10.0, -2.0, 3.0],
        [5.0, 3.0, -6.0, 8.0, 10.0],
        [-6.0, -10.0, 3.0, -10.0, 13.0],
        [5.0, -20.0, 5.0, 8.0, -2.0],
    ]
)
PAPER_L.setflags(write=False)


def design_gain(params: UAVParams | None = None, bandwidth: float | np.ndarray = 8.0) -> np.ndarray:
    """Observer gain L = Lambda pinv(B_d) for chosen error-decay rates [rad/s].

    B_d has rank 5 (d_v,k and d_p,k both reach only z_ddot, through 1/(m + m_p)), so -L B_d =
    -Lambda P with P the projector onto the observable disturbance directions: each observable
    error component decays at its rate in `bandwidth` and the split of the vertical force between
    UAV and payload is not observable (eigenvalue 0, estimated half and half). With a scalar
    bandwidth all five non-zero eigenvalues equal -bandwidth.

    Args:
        params: physical parameters (default: the paper's).
        bandwidth: decay rate(s) > 0, scalar or shape (6,) per disturbance component.

    Returns:
        L, shape (6, 16), non-zero only in the velocity columns.
    """
    lam = np.broadcast_to(np.asarray(bandwidth, dtype=float), (N_DIST,))
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise ValueError(f"bandwidth must be positive and finite, got {bandwidth!r}")
    _, _, B_d = linearize(params or UAVParams())
    return np.diag(lam) @ np.linalg.pinv(B_d)


FORMAT = "uav-payload-env controller gains"
VERSION = 1
TUNED_DIR = Path(__file__).resolve().parent / "tuned"
_GAIN_LENGTHS = {
    f.name: (4 if f.name.endswith("_active") else 2) for f in fields(ControllerGains) if f.name != "max_tilt"
}
_DESIGNS = ("paper", "bandwidth")


# Bounds of a gains file's values (the shipped: gains up to 65, decay rates up to 34 rad/s). A gain
# of 1e308 made the control law's commands NaN; a decay rate beyond the observer's RK5 stability at
# the 2 ms step (about 3.3 / 0.002 s) makes it diverge, and the clip restarting it silences it.
MAX_GAIN = 1e4
MAX_BANDWIDTH = 1e3  # [rad/s]
MAX_GAINS_FILE_BYTES = 2**20


class GainsFileError(ValueError):
    """A gains file that is missing, unreadable or has an invalid field."""


@dataclass(frozen=True)
class ObserverDesign:
    """How the DOBC observer gain L is made.

    Attributes:
        design: "paper" (L of Eq. 32) or "bandwidth" (`design_gain`, error-decay rates).
        bandwidth: with "bandwidth", the six decay rates [rad/s] of (d_v, d_p) (x, y, z each).
    """

    design: str = "paper"
    bandwidth: tuple | None = None

    def __post_init__(self) -> None:
        if self.design not in _DESIGNS:
            raise ValueError(f"observer design must be one of {_DESIGNS}, got {self.design!r}")
        if self.design == "bandwidth":
            rates = tuple(float(v) for v in np.broadcast_to(np.asarray(self.bandwidth, dtype=float), (6,)))
            if not all(0 < v < math.inf for v in rates):
                raise ValueError(f"observer bandwidth must be positive and finite, got {self.bandwidth!r}")
            object.__setattr__(self, "bandwidth", rates)
        elif self.bandwidth is not None:
            raise ValueError("the paper's observer gain takes no bandwidth")

    def gain(self, params: UAVParams | None = None) -> np.ndarray:
        """L (6, 16) for the nominal model `params`."""
        if self.design == "paper":
            return np.array(PAPER_L)
        return design_gain(params or UAVParams(), np.array(self.bandwidth))

    def to_dict(self) -> dict:
        if self.design == "paper":
            return {"design": "paper"}
        return {"design": "bandwidth", "bandwidth": list(self.bandwidth)}


@dataclass(frozen=True)
class TunedGains:
    """The contents of a gains file that the controllers use, plus its record.

    Attributes:
        base: "dobc" or "reference".
        gains: Eqs. 25 and 28.
        observer: the DOBC observer's design, None for the Reference controller.
        record: everything else in the file (study, metrics, versions), unchecked.
        source: the file it was read from, if any.
    """

    base: str
    gains: ControllerGains
    observer: ObserverDesign | None = None
    record: dict = field(default_factory=dict, compare=False)
    source: str | None = field(default=None, compare=False)

    def observer_gain(self, params: UAVParams | None = None) -> np.ndarray | None:
        """L (6, 16) of the observer, or None (Reference; or the default L)."""
        return None if self.observer is None else self.observer.gain(params)

    def to_dict(self) -> dict:
        """The JSON object of a gains file (record fields after the checked ones)."""
        out = {"format": FORMAT, "version": VERSION, "base": self.base, "gains": gains_to_dict(self.gains)}
        out["observer"] = None if self.observer is None else self.observer.to_dict()
        out.update({k: v for k, v in self.record.items() if k not in out})
        return out

    def write(self, path: str | Path) -> Path:
        """Write the file (floats as the shortest repr that reads back to the same double)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")  # whole or not at all
        return path


def gains_to_dict(gains: ControllerGains) -> dict:
    """ControllerGains as plain JSON types (lists of floats, max_tilt in rad)."""
    out = {name: [float(v) for v in getattr(gains, name)] for name in _GAIN_LENGTHS}
    out["max_tilt"] = float(gains.max_tilt)
    return out


def tuned_gains_path(base: str) -> Path:
    """The shipped gains file of a base: baselines/tuned/<base>.json."""
    if base not in ("dobc", "reference"):
        raise ValueError(f"no tuned gains for base {base!r}; available: 'dobc', 'reference'")
    return TUNED_DIR / f"{base}.json"


def _number(where: str, value, positive: bool = True) -> float:
    # bool is an int in Python; a JSON true is not a gain.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise GainsFileError(f"{where} must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise GainsFileError(f"{where} must be finite, got {value!r}")
    if positive and v <= 0:
        raise GainsFileError(f"{where} must be positive, got {value!r}")
    return v


def _numbers(where: str, value, n: int) -> tuple:
    if not isinstance(value, list) or len(value) != n:
        raise GainsFileError(f"{where} must be a list of {n} numbers, got {value!r}")
    return tuple(_number(f"{where}[{i}]", v) for i, v in enumerate(value))


def _parse(data, source: str) -> TunedGains:
    def fail(message: str):
        raise GainsFileError(f"{source}: {message}")

    if not isinstance(data, dict):
        fail(f"the file must hold a JSON object, got {type(data).__name__}")
    for key in ("format", "base", "gains", "observer"):
        if key not in data:
            fail(f"missing field {key!r}")
    if data["format"] != FORMAT:
        fail(f"format must be {FORMAT!r}, got {data['format']!r}")
    if data.get("version") != VERSION:
        fail(f"version must be {VERSION}, got {data.get('version')!r}")
    base = data["base"]
    if base not in ("dobc", "reference"):
        fail(f"base must be 'dobc' or 'reference', got {base!r}")
    raw = data["gains"]
    if not isinstance(raw, dict):
        fail(f"gains must be an object, got {type(raw).__name__}")
    expected = set(_GAIN_LENGTHS) | {"max_tilt"}
    for key in sorted(expected - set(raw)):
        fail(f"missing field 'gains.{key}'")
    for key in sorted(set(raw) - expected):
        fail(f"unknown field 'gains.{key}'")
    try:
        values = {name: _numbers(f"gains.{name}", raw[name], n) for name, n in _GAIN_LENGTHS.items()}
        values["max_tilt"] = _number("gains.max_tilt", raw["max_tilt"])
    except GainsFileError as e:
        fail(str(e))
    for name, entries in values.items():
        if name != "max_tilt" and max(entries) > MAX_GAIN:
            fail(f"gains.{name} must be at most {MAX_GAIN:g}, got {max(entries)!r}")
    if not values["max_tilt"] < math.pi / 2:
        fail(f"gains.max_tilt must be below pi/2 rad, got {raw['max_tilt']!r}")
    gains = ControllerGains(**values)
    observer = _parse_observer(data["observer"], base, fail)
    record = {k: v for k, v in data.items() if k not in ("format", "version", "base", "gains", "observer")}
    return TunedGains(base=base, gains=gains, observer=observer, record=record, source=source)


def _parse_observer(raw, base: str, fail) -> ObserverDesign | None:
    if base == "reference":
        if raw is not None:
            fail("observer must be null for the Reference controller (it has no observer)")
        return None
    if not isinstance(raw, dict):
        fail(f"observer must be an object for base 'dobc', got {raw!r}")
    design = raw.get("design")
    if design not in _DESIGNS:
        fail(f"observer.design must be one of {list(_DESIGNS)}, got {design!r}")
    unknown = set(raw) - {"design", "bandwidth"}
    if unknown:
        fail(f"unknown field 'observer.{sorted(unknown)[0]}'")
    if design == "paper":
        if "bandwidth" in raw:
            fail("observer.bandwidth is not used with design 'paper'; remove it")
        return ObserverDesign("paper")
    if "bandwidth" not in raw:
        fail("missing field 'observer.bandwidth'")
    try:
        rates = _numbers("observer.bandwidth", raw["bandwidth"], 6)
    except GainsFileError as e:
        fail(str(e))
    if max(rates) > MAX_BANDWIDTH:
        fail(f"observer.bandwidth must be at most {MAX_BANDWIDTH:g} rad/s, got {max(rates)!r}")
    return ObserverDesign("bandwidth", rates)


def load_tuned_gains(source: str | Path) -> TunedGains:
    """Read and check a gains file.

    Args:
        source: "dobc" or "reference" (the shipped file in baselines/tuned/) or a path.

    Raises:
        GainsFileError: the file is missing, is not JSON, or a field is missing or invalid
            (missing key, wrong type, negative or non-finite gain); the message names the field.
    """
    import stat

    path = tuned_gains_path(source) if source in ("dobc", "reference") else Path(source)
    try:
        if not stat.S_ISREG(path.stat().st_mode):  # a FIFO or a device could block or never end
            raise GainsFileError(f"gains file {path} is not a regular file")
        with open(path, "rb") as f:
            raw = f.read(MAX_GAINS_FILE_BYTES + 1)
    except OSError as e:
        raise GainsFileError(f"cannot read gains file {path}: {e.strerror or e}") from None
    if len(raw) > MAX_GAINS_FILE_BYTES:
        raise GainsFileError(f"{path}: larger than the {MAX_GAINS_FILE_BYTES} byte limit for a gains file")
    try:
        # NaN and Infinity are not JSON; Python's reader accepts them, so they are caught below.
        data = json.loads(raw.decode("utf-8"))
    except RecursionError:
        raise GainsFileError(f"{path}: nested too deeply to be a gains file") from None
    except ValueError as e:  # UnicodeDecodeError, JSONDecodeError, an integer of too many digits
        raise GainsFileError(f"{path}: not valid JSON ({type(e).__name__}: {str(e)[:200]})") from None
    return _parse(data, str(path))
