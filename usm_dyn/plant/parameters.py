"""Physical parameters of the USM: link kinds, hydrodynamics, environment.

The values live in ``urdf/usm_params.toml`` next to the URDF files (spec §2-3);
this module gives them types and validation. Every dataclass is frozen and
checks itself in ``__post_init__``, so an object that exists is valid.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.resources
import json
import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin

from usm_dyn.errors import ParameterError, ParameterFileError, summarize
from usm_dyn.plant.state import as_real_array

#: Names of the drag coefficients in ``theta``, in order (thesis 4.17).
THETA_NAMES = ("C_d1", "C_d4", "C_dC", "C_dL")

#: Joint axis letters accepted in a chain description.
AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def data_dir() -> Path:
    """Folder holding the URDF files and ``usm_params.toml``.

    ``$USM_DYN_DATA`` overrides the default: the package data ``usm_dyn.data``,
    which is the repository's ``urdf/`` folder (installed under that name).
    """
    env = os.environ.get("USM_DYN_DATA")
    return Path(env) if env else Path(str(importlib.resources.files("usm_dyn.data")))


def param_vector(name: str, value: Any, size: int) -> tuple[float, ...]:
    """``value`` as a tuple of ``size`` finite floats (a flat list, not a
    matrix), or a ParameterError."""
    arr = as_real_array(value, name, f"{size} numbers", ParameterError)
    if arr.ndim > 1:
        raise ParameterError(f"{name}: expected a flat list of {size} numbers, got shape {arr.shape}")
    arr = arr.reshape(-1)
    if arr.size != size:
        raise ParameterError(f"{name}: expected {size} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite numbers, got {summarize(arr)}")
    return tuple(float(v) for v in arr)


def positive_number(name: str, value, allow_zero: bool = False) -> float:
    """``value`` as a float > 0 (>= 0 with ``allow_zero``), or a ParameterError
    naming ``name``. Shared by every parameter and gains dataclass."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
        raise ParameterError(f"{name}: expected a finite number, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ParameterError(f"{name}: expected a number {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return float(value)


def set_positive_fields(obj, owner: str, units: dict[str, str], allow_zero: bool = False) -> None:
    """Check each field of the frozen dataclass ``obj`` named in ``units`` (name -> unit) with
    :func:`positive_number` and store it as a float; errors name ``"<owner> <field> [<unit>]"``."""
    for name, unit in units.items():
        value = positive_number(f"{owner} {name} [{unit}]", getattr(obj, name), allow_zero=allow_zero)
        object.__setattr__(obj, name, value)


def point3(name: str, value) -> tuple[float, float, float]:
    """``value`` as 3 finite coordinates, or a ParameterError naming ``name`` [m]."""
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        v = np.zeros(0)
    if v.size != 3 or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name}: expected 3 finite coordinates [m], got {value!r}")
    return tuple(v.tolist())


@dataclass(frozen=True)
class Thruster:
    """One thruster, fixed on a link (thesis 2.30).

    Attributes:
        point: Point of attack r_t in the link frame [m].
        direction: Unit thrust direction beta_t in the link frame [-].
    """

    point: tuple[float, float, float]
    direction: tuple[float, float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "point", param_vector("thruster point", self.point, 3))
        d = param_vector("thruster direction", self.direction, 3)
        if abs(np.linalg.norm(d) - 1.0) > 1e-9:
            raise ParameterError(f"thruster direction: expected a unit vector, got {d}")
        object.__setattr__(self, "direction", d)

    @property
    def wrench(self) -> np.ndarray:
        """Column of B_i: ``[beta; r x beta]`` per unit thrust (thesis 2.30)."""
        beta = np.array(self.direction)
        return np.concatenate([beta, np.cross(self.point, beta)])


@dataclass(frozen=True)
class LinkKind:
    """A link kind (spec §2): a cylinder with a ballast rod along its bottom.

    Attributes:
        name: Kind letter, e.g. ``"L"``.
        length: Link length l [m].
        radius: Cylinder radius r [m].
        mass: Link mass m [kg].
        hydrodynamic: Whether drag and added mass act on the link (S links
            have none, spec §3).
        thrusters: Thrusters on the link, in u_T order.
        thesis_name: The thesis's name of the kind (table 3.1).
    """

    name: str
    length: float
    radius: float
    mass: float
    hydrodynamic: bool
    thrusters: tuple[Thruster, ...] = ()
    thesis_name: str = ""

    def __post_init__(self) -> None:
        for field in ("length", "radius", "mass"):
            positive_number(f"link kind {self.name!r} {field}", getattr(self, field))
        object.__setattr__(self, "thrusters", tuple(self.thrusters))

    @property
    def com(self) -> np.ndarray:
        """Centre of gravity r_g = [l/2, 0, -r/2] in the link frame [m] (spec §2)."""
        return np.array([self.length / 2, 0.0, -self.radius / 2])

    @property
    def cob(self) -> np.ndarray:
        """Centre of buoyancy r_b = [l/2, 0, 0] in the link frame [m] (spec §2)."""
        return np.array([self.length / 2, 0.0, 0.0])

    @property
    def inertia_com(self) -> np.ndarray:
        """Rotational inertia about the centre of gravity [kg m^2] (spec §2):
        ``diag(m r^2/2, m(3r^2/8 + l^2/12), m(r^2/8 + l^2/12))``."""
        m, r, l = self.mass, self.radius, self.length
        return np.diag([m * r**2 / 2, m * (3 * r**2 / 8 + l**2 / 12), m * (r**2 / 8 + l**2 / 12)])


@dataclass(frozen=True)
class Environment:
    """The water and gravity (spec §1).

    Attributes:
        rho: Water density [kg/m^3].
        gravity: Gravity vector in the inertial frame (z up) [m/s^2].
    """

    rho: float = 1000.0
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)

    def __post_init__(self) -> None:
        positive_number("rho", self.rho)
        object.__setattr__(self, "gravity", param_vector("gravity", self.gravity, 3))


@dataclass(frozen=True)
class HydroParams:
    """Hydrodynamic coefficients of the L and M links (spec §3, thesis 2.35-2.39).

    Attributes:
        C_d1: Nonlinear surge drag coefficient [-].
        C_d4: Nonlinear roll drag coefficient [-].
        C_dC: Nonlinear crossflow drag coefficient [-].
        C_dL: Linear drag coefficient [-].
        v_ref: Linear drag reference speed [m/s].
        alpha_L: Linear drag ratio in surge [-].
        gamma_L: Linear drag ratio in roll [-].
        C_a: Added mass coefficient of the cross-section [-].
        alpha_A: Added mass ratio in surge [-].
        quadrature_nodes: Gauss-Legendre nodes for the crossflow integrals.
    """

    C_d1: float = 0.2
    C_d4: float = 0.1
    C_dC: float = 0.8
    C_dL: float = 0.1
    v_ref: float = 1.0
    alpha_L: float = 0.1
    gamma_L: float = 0.1
    C_a: float = 1.0
    alpha_A: float = 0.2
    quadrature_nodes: int = 10

    def __post_init__(self) -> None:
        for name in (*THETA_NAMES, "alpha_L", "gamma_L", "C_a", "alpha_A"):
            positive_number(name, getattr(self, name), allow_zero=True)
        positive_number("v_ref", self.v_ref)
        n = self.quadrature_nodes
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ParameterError(f"quadrature_nodes: expected an integer >= 1, got {n!r}")

    @property
    def theta(self) -> np.ndarray:
        """The drag parameter vector ``[C_d1, C_d4, C_dC, C_dL]`` (thesis 4.17)."""
        return np.array([getattr(self, k) for k in THETA_NAMES])

    def with_theta(self, theta: Sequence[float]) -> "HydroParams":
        """A copy with the drag coefficients replaced by ``theta`` (4 values >= 0)."""
        values = param_vector("theta [C_d1, C_d4, C_dC, C_dL]", theta, 4)
        return dataclasses.replace(self, **dict(zip(THETA_NAMES, values)))


@dataclass(frozen=True)
class ChainSpec:
    """A serial chain: link kinds tail -> head and the joint axes between them.

    Attributes:
        links: Kind names of links 0..n, e.g. ``"LSLSMSLSL"``.
        joint_axes: Axis letters of joints 1..n, each in the parent link's
            frame, e.g. ``"yzyzzyzy"`` (spec §2).
    """

    links: str
    joint_axes: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "links", "".join(self.links))
        object.__setattr__(self, "joint_axes", "".join(self.joint_axes).lower())
        if not self.links:
            raise ParameterError("chain: expected at least one link")
        if len(self.joint_axes) != len(self.links) - 1:
            raise ParameterError(
                f"chain: {len(self.links)} links need {len(self.links) - 1} joint axes, "
                f"got {len(self.joint_axes)} ({self.joint_axes!r})"
            )
        bad = sorted(set(self.joint_axes) - set(AXES))
        if bad:
            raise ParameterError(f"chain: joint axes must be x, y or z, got {bad}")

    @property
    def n_joints(self) -> int:
        """Number of joints n (one fewer than the links)."""
        return len(self.joint_axes)


@dataclass(frozen=True)
class VariantSpec:
    """A named robot configuration with its committed URDF file."""

    name: str
    urdf: str
    chain: ChainSpec


def _limit(name: str, value, sign: int) -> float:
    """A thrust or torque limit: a number (inf allowed) of the given sign (0 allowed)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or math.isnan(value):
        raise ParameterError(f"{name}: expected a number (inf for none), got {value!r}")
    if value * sign < 0:
        raise ParameterError(f"{name}: expected a number {'>= 0' if sign > 0 else '<= 0'}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class ActuatorSet:
    """One set of actuator parameters, spec §9 (``[actuators.<name>]`` in the file).

    Every thruster of a robot gets the thruster values, every joint the joint
    values (:class:`usm_dyn.plant.actuators.Actuators`).

    Attributes:
        name: The set's name (``ideal``, ``t200``).
        thrust_max: Largest forward thrust, along the thruster's direction [N] (>= 0; inf: none).
        thrust_min: Largest reverse thrust, negative [N] (<= 0; -inf: none).
        dead_band: Commands with ``|u| <`` this give no thrust [N] (>= 0).
        thrust_time_constant: First-order lag of the thrust [s] (0: none).
        power_forward: ``c`` of ``P = c |T|^exponent`` forward [W / N^exponent].
        power_reverse: The same in reverse.
        power_exponent: The exponent of the power fit [-].
        joint_torque_max: Joint torque limit, symmetric [N m] (> 0; inf: none).
        joint_time_constant: First-order lag of the joint torque [s] (0: none).
    """

    name: str
    thrust_max: float
    thrust_min: float
    dead_band: float
    thrust_time_constant: float
    power_forward: float
    power_reverse: float
    power_exponent: float
    joint_torque_max: float
    joint_time_constant: float

    def __post_init__(self) -> None:
        where = f"actuators {self.name!r}"
        object.__setattr__(self, "thrust_max", _limit(f"{where} thrust_max [N]", self.thrust_max, +1))
        object.__setattr__(self, "thrust_min", _limit(f"{where} thrust_min [N]", self.thrust_min, -1))
        if self.thrust_min >= self.thrust_max:
            raise ParameterError(
                f"{where}: thrust_min {self.thrust_min:g} N must lie below thrust_max {self.thrust_max:g} N"
            )
        for field in ("dead_band", "thrust_time_constant", "power_forward", "power_reverse", "joint_time_constant"):
            object.__setattr__(self, field, positive_number(f"{where} {field}", getattr(self, field), allow_zero=True))
        object.__setattr__(self, "power_exponent", positive_number(f"{where} power_exponent", self.power_exponent))
        torque = _limit(f"{where} joint_torque_max [N m]", self.joint_torque_max, +1)
        if torque == 0:
            raise ParameterError(f"{where} joint_torque_max [N m]: expected a number > 0, got 0")
        object.__setattr__(self, "joint_torque_max", torque)
        if self.dead_band >= min(self.thrust_max, -self.thrust_min):
            raise ParameterError(f"{where} dead_band: {self.dead_band:g} N leaves no thrust below the limits")


@dataclass(frozen=True, eq=False)
class InertialOverride:
    """Per-link rigid bodies and added mass that replace those of the URDF and
    the parameter file (spec §10: a model that differs from the plant, a
    carried payload), with the displaced volumes (hence buoyancy) kept.

    Attributes:
        dynamic_parameters: Per link, Pinocchio's dynamic parameters ``[m, m c,
            I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` of its rigid body, the inertia
            about the link frame's origin [kg, kg m, kg m^2], shape (n_links, 10).
        added_mass_scale: Per link, the factor on its added-mass matrix (the
            ``C_a`` of spec §3 scaled) [-], shape (n_links,); 1 for a link without.
    """

    dynamic_parameters: np.ndarray
    added_mass_scale: np.ndarray

    def __post_init__(self):
        dp = np.array(self.dynamic_parameters, dtype=float)
        scale = np.array(self.added_mass_scale, dtype=float)
        if dp.ndim != 2 or dp.shape[1] != 10 or scale.shape != (dp.shape[0],):
            raise ParameterError(
                f"inertial override: expected dynamic_parameters (n_links, 10) and "
                f"added_mass_scale (n_links,), got {dp.shape} and {scale.shape}"
            )
        if not (np.all(np.isfinite(dp)) and np.all(np.isfinite(scale))):
            raise ParameterError("inertial override: the values must be finite")
        if np.any(scale <= 0):
            raise ParameterError(f"inertial override: added_mass_scale must be positive, got {summarize(scale)}")
        for i, row in enumerate(dp):
            # Physical consistency: the pseudo-inertia is positive definite (Wensing et al. 2017).
            m = row[0]
            if m <= 0 or np.linalg.eigvalsh(pin.PseudoInertia.FromDynamicParameters(row).toMatrix()).min() <= 0:
                raise ParameterError(
                    f"inertial override: link {i}'s rigid body is not physical (mass {m} kg, "
                    "or its pseudo-inertia is not positive definite)"
                )
        object.__setattr__(self, "dynamic_parameters", dp)
        object.__setattr__(self, "added_mass_scale", scale)

    def digest(self) -> str:
        """SHA-256 of the values (the compiled backend's cache key)."""
        return hashlib.sha256(self.dynamic_parameters.tobytes() + self.added_mass_scale.tobytes()).hexdigest()


@dataclass(frozen=True)
class UsmParameters:
    """Everything in ``usm_params.toml``."""

    environment: Environment
    hydro: HydroParams
    link_kinds: Mapping[str, LinkKind]
    variants: Mapping[str, VariantSpec]
    source: str = ""
    actuator_sets: Mapping[str, ActuatorSet] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "link_kinds", MappingProxyType(dict(self.link_kinds)))
        object.__setattr__(self, "variants", MappingProxyType(dict(self.variants)))
        object.__setattr__(self, "actuator_sets", MappingProxyType(dict(self.actuator_sets)))
        for v in self.variants.values():
            self.check_chain(v.chain)

    def check_chain(self, chain: ChainSpec) -> None:
        """Raise :class:`ParameterError` if ``chain`` names an unknown link kind."""
        unknown = sorted(set(chain.links) - set(self.link_kinds))
        if unknown:
            raise ParameterError(
                f"chain {chain.links!r}: unknown link kinds {unknown}; known kinds are {sorted(self.link_kinds)}"
            )

    def actuator_set(self, name: str) -> ActuatorSet:
        """The actuator set ``name`` (spec §9), or a ParameterError listing the known ones."""
        if name not in self.actuator_sets:
            raise ParameterError(
                f"actuators: unknown set {name!r}; {self.source or 'the parameter file'} defines "
                f"{sorted(self.actuator_sets)}"
            )
        return self.actuator_sets[name]

    def kinds_of(self, chain: ChainSpec) -> list[LinkKind]:
        self.check_chain(chain)
        return [self.link_kinds[k] for k in chain.links]

    def digest(self) -> str:
        """SHA-256 of the parameter values (a cache and provenance key)."""
        blob = json.dumps(_jsonable(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()


def _jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.name != "source"}
    if isinstance(obj, Mapping):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (tuple, list)):
        return [_jsonable(v) for v in obj]
    return obj


def _table(value, path: Path, where: str) -> dict:
    if not isinstance(value, dict):
        raise ParameterFileError(f"{path}: [{where}] must be a table, got {type(value).__name__}")
    return value


def _build(cls, table: dict, path: Path, where: str, optional: tuple[str, ...] = (), **extra):
    """``cls(**table, **extra)``, with an error naming the file, the table and the field.

    Every field of ``cls`` must be in the table (the file is the normative
    record of the parameters: a default must not stand in for a forgotten
    value), except those in ``extra`` and ``optional``."""
    table = _table(table, path, where)
    fields = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(table) - set(fields))
    if unknown:
        raise ParameterFileError(
            f"{path}: [{where}] has unknown fields {unknown}; expected some of {sorted(set(fields) - set(extra))}"
        )
    missing = [name for name in fields if name not in table and name not in extra and name not in optional]
    if missing:
        raise ParameterFileError(f"{path}: [{where}] lacks the fields {missing}")
    try:
        return cls(**table, **extra)
    except ParameterError as exc:
        raise ParameterFileError(f"{path}: [{where}] {exc}") from exc
    except (TypeError, ValueError) as exc:  # e.g. a string where a number belongs
        raise ParameterFileError(f"{path}: [{where}] {exc}") from exc


def load_parameters(path: str | os.PathLike | None = None) -> UsmParameters:
    """Read and validate a parameter file.

    Args:
        path: TOML file; default ``data_dir() / "usm_params.toml"``.

    Raises:
        ParameterFileError: the file is missing, not valid TOML, lacks a table
            or a field, has an unknown field, or a value is out of range; the
            message names the file, the table and the field.
    """
    if path is not None and not isinstance(path, (str, os.PathLike)):
        raise ParameterFileError(f"parameter file: expected a path, got {type(path).__name__}")
    path = Path(path) if path is not None else data_dir() / "usm_params.toml"
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ParameterFileError(f"parameter file not found: {path}") from exc
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParameterFileError(f"cannot read parameter file {path}: {exc}") from exc
    missing = [name for name in ("environment", "hydrodynamics", "link_kinds", "variants") if name not in raw]
    if missing:
        raise ParameterFileError(f"{path}: lacks the tables {['[' + m + ']' for m in missing]}")
    kinds = {}
    for name, k in _table(raw["link_kinds"], path, "link_kinds").items():
        where = f"link_kinds.{name}"
        k = dict(_table(k, path, where))
        thrusters = tuple(
            _build(Thruster, th, path, f"{where}.thrusters[{i}]") for i, th in enumerate(k.pop("thrusters", []))
        )
        kinds[name] = _build(LinkKind, k, path, where, optional=("thesis_name",), name=name, thrusters=thrusters)
    variants = {}
    for name, v in _table(raw["variants"], path, "variants").items():
        where = f"variants.{name}"
        v = dict(_table(v, path, where))
        try:
            chain = ChainSpec(v.pop("links"), v.pop("joint_axes"))
        except KeyError as exc:
            raise ParameterFileError(f"{path}: [{where}] lacks the field {exc.args[0]!r}") from exc
        except (ParameterError, TypeError, ValueError) as exc:
            raise ParameterFileError(f"{path}: [{where}] {exc}") from exc
        variants[name] = _build(VariantSpec, v, path, where, name=name, chain=chain)
    actuator_sets = {
        name: _build(ActuatorSet, a, path, f"actuators.{name}", name=name)
        for name, a in _table(raw.get("actuators", {}), path, "actuators").items()
    }
    try:
        return UsmParameters(
            environment=_build(Environment, raw["environment"], path, "environment"),
            hydro=_build(HydroParams, raw["hydrodynamics"], path, "hydrodynamics"),
            link_kinds=kinds,
            variants=variants,
            source=str(path),
            actuator_sets=actuator_sets,
        )
    except ParameterFileError:
        raise
    except ParameterError as exc:  # a check across tables (a variant naming an unknown kind)
        raise ParameterFileError(f"{path}: {exc}") from exc
