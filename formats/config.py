"""The config toolkit every config class uses: range checks, unknown keys, TOML files.

A config is a frozen dataclass built from one TOML table (``rig.toml [ur]``, ``sim.toml [daq]``,
``replay.toml [plan]``, ...). Each module names its table once as a :class:`ConfigTable` and
every check goes through it, so a bad value fails at load time with one line in one style,
whatever the area: the key (with its table), the bad value and the allowed range, or the
misspelt key and the keys the table allows. Each area raises its own error class (``ConfigError``
for the rig and the simulator, ``ReplayError``, ``RecorderError``, ``SiteMapError``) by passing it
in, so callers keep catching what they caught before.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from formats.errors import AuscultError, ConfigError
from formats.geometry import Matrix, check_transform, pose_vector_to_matrix

if TYPE_CHECKING:
    from collections.abc import Callable, Iterable, Mapping

_T = TypeVar("_T")


def check_range(
    name: str, value: object, low: float, high: float, *, error: type[AuscultError] = ConfigError
) -> None:
    """Refuse ``value`` unless it is a finite number (not a bool) in ``[low, high]``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (math.isfinite(value) and low <= value <= high)
    ):
        raise error(f"{name} = {value!r} must be a number in [{low}, {high}]")


def refuse_unknown_keys(
    table: Mapping[str, object],
    allowed: Iterable[str],
    *,
    where: str,
    error: type[AuscultError] = ConfigError,
) -> None:
    """Refuse any key of ``table`` outside ``allowed``, naming it, ``where`` and what is allowed."""
    allowed = sorted(allowed)
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise error(
            f"{where} has unknown key(s) {unknown}; allowed: {allowed} (check the spelling)"
        )


def parse_toml(
    text: str, *, origin: str, error: type[AuscultError] = ConfigError
) -> dict[str, Any]:
    """The TOML document ``text`` (read from ``origin``, named in the error)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{origin} is not valid TOML: {err}; fix the line it names") from err


def load_toml(
    path: str | Path, *, what: str, hint: str, error: type[AuscultError] = ConfigError
) -> dict[str, Any]:
    """Read the TOML file ``path``.

    ``what`` names it in messages (``rig config``); ``hint`` says where to start when it does
    not exist (``start from examples/rig.toml``).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError as err:
        raise error(f"{what} {p} does not exist; {hint}") from err
    except (OSError, UnicodeDecodeError) as err:
        raise error(f"cannot read the {what} {p}: {err}; check its permissions") from err
    return parse_toml(text, origin=str(p), error=error)


def load_config(
    path: str | Path,
    build: Callable[[dict[str, Any]], _T],
    *,
    what: str,
    hint: str,
    error: type[AuscultError] = ConfigError,
) -> _T:
    """``build`` applied to the TOML file ``path``; every error names the file."""
    doc = load_toml(path, what=what, hint=hint, error=error)
    try:
        return build(doc)
    except (error, TypeError, ValueError) as err:
        raise error(f"{path}: {err}") from err


def parse_transform(value: object, name: str) -> Matrix:
    """A 4x4 rigid transform from a pose vector ``[x, y, z, rx, ry, rz]`` or a 4x4 matrix.

    The rig config and the sim config both give transforms either way (UR pose vectors are what
    a pendant shows, matrices what a calibration writes).
    """
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"{name} = {value!r} is not a list of numbers") from err
    if array.shape == (6,):
        if not np.all(np.isfinite(array)):
            raise ConfigError(f"{name} = {value!r} must be finite")
        return pose_vector_to_matrix(array)
    if array.shape == (4, 4):
        try:
            return check_transform(array, name=name)
        except AuscultError as err:
            raise ConfigError(str(err)) from err
    raise ConfigError(
        f"{name} must be a pose [x, y, z, rx, ry, rz] (metres, axis-angle radians) or a 4x4 "
        f"matrix, got shape {array.shape}"
    )


@dataclass(frozen=True)
class ConfigTable:
    """One TOML table's checks, naming the table in every message.

    ``table`` is the table's name (``"ur"``; empty for a document's top level) and ``document``
    says which file it belongs to where two files have tables of the same name (``"sim"``,
    ``"replay"``; empty for the rig config). Key names in messages read ``sim daq.port``.
    """

    table: str
    document: str = ""
    error: type[AuscultError] = ConfigError

    def key(self, name: str) -> str:
        """The qualified name of one key (``sim daq.port``)."""
        qualified = f"{self.table}.{name}" if self.table else name
        return f"{self.document} {qualified}" if self.document else qualified

    @property
    def where(self) -> str:
        """The table as messages name it (``sim [daq]``, ``[ur]``, ``the replay config``)."""
        if not self.table:
            return f"the {self.document or 'rig'} config"
        return f"{self.document} [{self.table}]" if self.document else f"[{self.table}]"

    def check_range(self, name: str, value: object, low: float, high: float) -> None:
        """Refuse ``value`` of key ``name`` unless it is a number in ``[low, high]``."""
        check_range(self.key(name), value, low, high, error=self.error)

    def refuse_unknown(self, table: Mapping[str, object], allowed: Iterable[str]) -> None:
        """Refuse any key of ``table`` outside ``allowed``."""
        refuse_unknown_keys(table, allowed, where=self.where, error=self.error)

    def require_tables(self, doc: Mapping[str, object], names: Iterable[str]) -> None:
        """Refuse a key of ``doc`` among ``names`` whose value is not a table."""
        for name in names:
            if name in doc and not isinstance(doc[name], dict):
                raise self.error(
                    f"{self.where}: [{name}] must be a table, got {doc[name]!r}; write it as "
                    f"a [{name}] section"
                )

    def build(self, cls: type[_T], table: Mapping[str, Any]) -> _T:
        """``cls(**table)`` for a dataclass ``cls``, refusing keys that are not its fields."""
        self.refuse_unknown(table, (f.name for f in fields(cls)))  # type: ignore[arg-type]
        return cls(**dict(table))
