"""The state layout of the uncertain kinematic differential-drive model (paper eq. 1).

    x = [X, Y, psi, wR, wL, RR, RL, b]        the paper's 8 states
    x = [X, Y, psi, wR, wL, RR, RL, b, T]     with the effective track calibrated

X, Y [m] position of the robot's reference point in the working frame, psi [rad]
yaw, wR, wL [rad/s] right and left wheel angular speeds, RR, RL [m] right and
left wheel radii, b [rad/s] gyro yaw-rate bias, T [m] the effective track
width: the track the yaw rate (wR RR - wL RL) / T implies. A skid-steer robot
turns as if its track were wider than the physical one, so T is a calibration
state, present only when it is estimated (``StateLayout(track=True)``);
otherwise the model uses the configured geometry's track width.

The indices are named once, here, and used everywhere else. ``STATE_DIM``,
``STATE_NAMES``, ``STATE_UNITS``, ``POSE``, ``WHEEL_SPEEDS`` and
``CALIBRATION`` describe the paper's 8-state layout; ``StateLayout`` gives
the same for either layout, and the calibration groups' indices.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum
from itertools import combinations

import numpy as np

from .errors import ConfigError


class S(IntEnum):
    """Indices into the state vector (T exists only in the track layout)."""

    X = 0
    Y = 1
    PSI = 2
    WR = 3
    WL = 4
    RR = 5
    RL = 6
    B = 7
    T = 8


# the paper's 8-state layout
STATE_DIM = 8
STATE_NAMES: tuple[str, ...] = ("X", "Y", "psi", "wR", "wL", "RR", "RL", "b")
STATE_UNITS: tuple[str, ...] = ("m", "m", "rad", "rad/s", "rad/s", "m", "m", "rad/s")
TRACK_NAME, TRACK_UNIT = "T", "m"

POSE = np.array([S.X, S.Y, S.PSI])
WHEEL_SPEEDS = np.array([S.WR, S.WL])
# The model-uncertainty states of the paper: both wheel radii and the gyro bias.
CALIBRATION = np.array([S.RR, S.RL, S.B])

# Calibration groups (the unit of ablation): each is estimated online or frozen at nominal as a whole.
CALIBRATION_GROUPS: dict[str, tuple[int, ...]] = {
    "radii": (S.RR, S.RL),
    "bias": (S.B,),
    "track": (S.T,),
}
GROUP_NAMES: tuple[str, ...] = tuple(CALIBRATION_GROUPS)
# the paper's choice: both radii and the gyro bias
DEFAULT_CALIBRATION: tuple[str, ...] = ("radii", "bias")


def calibration_groups(groups: Iterable[str], where: str = "calibrate") -> tuple[str, ...]:
    """Validated group names in canonical order (radii, bias, track).

    ConfigError naming ``where`` for an unknown name (listing the allowed
    ones), a duplicate, or something that is not a list of names.
    """
    if isinstance(groups, (str, bytes)) or not isinstance(groups, Iterable):
        raise ConfigError(f"{where} must be a list of calibration groups ({', '.join(GROUP_NAMES)}), got {groups!r}")
    names = list(groups)
    for name in names:
        if not isinstance(name, str) or name not in CALIBRATION_GROUPS:
            raise ConfigError(f"{where}: unknown calibration group {name!r}; allowed: {', '.join(GROUP_NAMES)}")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise ConfigError(f"{where}: calibration group(s) {', '.join(duplicates)} given more than once")
    return tuple(g for g in GROUP_NAMES if g in names)


def parse_calibrate(text: str | None, option: str = "--calibrate") -> tuple[str, ...] | None:
    """``radii,bias`` | ``all`` | ``none`` -> the groups in canonical order (None for None); ``option``
    names the setting in the error."""
    if text is None:
        return None
    text = str(text).strip()
    if text == "all":
        return GROUP_NAMES
    if text == "none":
        return ()
    names = [g.strip() for g in text.split(",") if g.strip()]
    if not names:
        raise ConfigError(f"{option} {text!r}: give groups ({', '.join(GROUP_NAMES)}), all or none")
    return calibration_groups(names, option)


def ablation(groups: Iterable[str] = GROUP_NAMES) -> tuple[tuple[str, ...], ...]:
    """Every subset of ``groups`` in canonical order: (), the singles, the pairs, ..., all (the ablation)."""
    valid = calibration_groups(groups, "ablation groups")
    return tuple(c for k in range(len(valid) + 1) for c in combinations(valid, k))


def calibration_label(value: bool | Iterable[str] | None) -> str:
    """A calibration setting in tables and results: 'on' / 'off' for a bool, else the groups joined by '+'
    ('off' when empty)."""
    if isinstance(value, (bool, np.bool_)):
        return "on" if value else "off"
    groups = tuple(value or ())
    return "+".join(groups) if groups else "off"


@dataclass(frozen=True)
class StateLayout:
    """One of the two state layouts: the paper's 8 states, or 9 with the effective track T.

    dim: state size; names, units: per state; ``group_indices(g)`` the
    indices of calibration group g present in this layout.
    """

    track: bool = False

    @classmethod
    def for_groups(cls, groups: Iterable[str]) -> StateLayout:
        """The layout that estimates these calibration groups (T is a state only when ``track`` is among them)."""
        return cls(track="track" in calibration_groups(groups))

    @classmethod
    def of_dim(cls, dim: int) -> StateLayout:
        """The layout with ``dim`` states; ValueError for any other size."""
        for layout in LAYOUTS:
            if layout.dim == dim:
                return layout
        raise ValueError(f"no state layout has {dim} states; valid: {', '.join(str(la.dim) for la in LAYOUTS)}")

    @property
    def dim(self) -> int:
        return STATE_DIM + 1 if self.track else STATE_DIM

    @property
    def names(self) -> tuple[str, ...]:
        return STATE_NAMES + ((TRACK_NAME,) if self.track else ())

    @property
    def units(self) -> tuple[str, ...]:
        return STATE_UNITS + ((TRACK_UNIT,) if self.track else ())

    @property
    def groups(self) -> tuple[str, ...]:
        """The calibration groups whose states this layout has."""
        return tuple(g for g in GROUP_NAMES if g != "track" or self.track)

    def group_indices(self, group: str) -> np.ndarray:
        """Indices of calibration group ``group``'s states (empty when the layout lacks them)."""
        if group not in CALIBRATION_GROUPS:
            raise ConfigError(f"unknown calibration group {group!r}; allowed: {', '.join(GROUP_NAMES)}")
        if group not in self.groups:
            return np.array([], dtype=int)
        return np.array(CALIBRATION_GROUPS[group], dtype=int)

    def indices(self, groups: Iterable[str]) -> np.ndarray:
        """Indices of the states of the given groups, in state order."""
        idx = [i for g in calibration_groups(groups) for i in self.group_indices(g)]
        return np.array(sorted(idx), dtype=int)

    @property
    def calibration(self) -> np.ndarray:
        """Indices of every calibration state of this layout: [RR, RL, b] or [RR, RL, b, T]."""
        return self.indices(self.groups)

    def frozen(self, calibrated: Iterable[str]) -> np.ndarray:
        """Indices of this layout's calibration states NOT in the calibrated groups (held at nominal)."""
        calibrated = calibration_groups(calibrated)
        return self.indices([g for g in self.groups if g not in calibrated])


BASE_LAYOUT = StateLayout(track=False)
TRACK_LAYOUT = StateLayout(track=True)
LAYOUTS: tuple[StateLayout, ...] = (BASE_LAYOUT, TRACK_LAYOUT)
