"""Run configuration (TOML), validated before anything heavy starts (docs/running.md).

A run file has five tables; every key is optional except the tissue. Values that are physical
quantities can be plain numbers, in the unit the key names (``step_time = 1.0`` is seconds), or
strings with a unit (``"2 s"``, ``"500 ms"``, ``"1500 kg/m3"``, ``"24%"``); a unit that does not
fit the key is refused. Defaults reproduce the study's set-up (docs/running.md), except the step
time, which is chosen from the section (the study's was 1 s)::

    [tissue]
    mesh = "meshes/ew"            # a tissue mesh (stem) — or:
    # geometry = "grown/geometry.json"; mesh_size = "1 um"   (meshed first)
    # image = "section.png"; pixel_size = "0.441 um"; mesh_size = "1 um"   (segmented, then meshed)

    [material]
    moisture = "12%"              # ω, 0–30 %
    red = 1.0                     # lignin reduction factor, (0, 1]
    density = "1500 kg/m3"
    law = "hencky"                # the wall law: "hencky" (logarithmic strain), "svk" or "linear"
    barrier_j0 = 0.5              # inversion barrier below this det F (default 0.5 for hencky, 0.7 for
                                  # svk; docs: dolfdens.model.materials)
    barrier_factor = 3.0          # its stiffness, in units of the element's plane-strain bulk modulus

    [protocol]
    name = "P1"                   # P1 plates, P2 plates + transverse vibration, P3 fluid cavities
    strain = 0.5                  # P1/P2: final radial strain (plate travel / initial height)
    amplitude = "0 um"            # P2 only
    frequency = "0 Hz"            # P2 only
    tie_row_depth = "1 um"        # P1/P2, optional: tie only the outer-boundary nodes within this of a
                                  # plate's start (the node rows), later contacts frictionless; without
                                  # it every node that touches a plate is tied (rough plates)
    tie_friction = 0.5            # P1/P2: a tie holds a node up to this × its normal force, then it
                                  # slides (Coulomb); inf for a tie without limit
    temperature_start = "0 C"     # P3 only
    temperature_end = "15 C"      # P3 only (the study: 15 EW, 35 TW, 85 LW)

    [numerics]
    step_time = "auto"            # 3 lowest periods of the section (docs/running.md), "N periods", or a time
    mass_scaling = 1e12           # fixed factor on the whole model
    target_time_increment = ...   # optional: scale only elements below it
    safety = 0.9
    mass_damping = "0 1/s"
    bulk_viscosity = 0.06         # linear bulk viscosity b1 (ABAQUS/Explicit's default): damps the
                                  # ringing of small elements at the plates and in contact
    penalty_factor = 5.0
    outputs = 1000                # output intervals over the step
    energy_tolerance = 0.25       # abort when the energy balance is off by more than this fraction:
                                  # it catches instabilities; penalty springs near the stability
                                  # limit make the kinetic-energy measure noisy by several %
    retries = 20                  # an inverted element or a blown-up motion goes back to the last
                                  # good state with half the increment, this many times before the
                                  # increment is back at its estimate

    [output]
    field_frames = 50             # deformed shapes in fields.xdmf
    snapshot_strains = [0.1, 0.3, 0.5]
"""
from __future__ import annotations

import dataclasses
import os
import pathlib
import re
import tomllib
from typing import Any

from dolfdens import units
from dolfdens.errors import InputError
from dolfdens.model.materials import LAWS

# unit → factor to the internal unit, per kind of quantity
_UNITS: dict[str, dict[str, float]] = {
    "length": {"um": 1.0, "µm": 1.0, "micron": 1.0, "nm": 1e-3, "mm": 1e3},
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "min": 60.0},
    "frequency": {"hz": 1.0, "1/s": 1.0, "khz": 1e3},
    "rate": {"1/s": 1.0, "hz": 1.0},
    "stress": {"mpa": 1.0, "gpa": 1e3, "kpa": 1e-3, "pa": 1e-6},
    "density": {"kg/m3": 1.0, "kg/m^3": 1.0, "kg/m³": 1.0, "g/cm3": 1e3, "g/cm^3": 1e3, "g/cm³": 1e3},
    "temperature": {"c": 1.0, "°c": 1.0, "degc": 1.0},
    "expansion": {"1/c": 1.0, "1/°c": 1.0, "/c": 1.0, "/°c": 1.0},
}
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\s].*)?$")

PROTOCOLS = ("P1", "P2", "P3")


def parse_quantity(value: Any, key: str, kind: str) -> float:
    """A number in the key's unit, or a string ``"<number> <unit>"`` with a unit of ``kind``."""
    if isinstance(value, bool):
        raise InputError(f"{key} = {value!r}: expected a number or a quantity with a unit")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise InputError(f"{key} = {value!r}: expected a number or a quantity such as \"2 {next(iter(_UNITS[kind]))}\"")
    match = _QUANTITY.match(value)
    if match is None:
        raise InputError(f"{key} = {value!r}: cannot read a number with a unit")
    number, unit = float(match.group(1)), (match.group(2) or "").strip()
    if not unit:
        return number
    factor = _UNITS[kind].get(unit.lower().replace(" ", ""))
    if factor is None:
        allowed = ", ".join(sorted(_UNITS[kind]))
        raise InputError(f"{key} = {value!r}: unit {unit!r} is not a unit of {kind}; allowed: {allowed}")
    return number * factor


def _fraction(value: Any, key: str) -> float:
    return units.parse_fraction(value, key)


def reaches_strain(strain: float, target: float) -> bool:
    """Whether a radial strain (fraction) has reached ``target`` (snapshots, study metrics).

    A run's last step lands exactly on its step time, where the smooth step is exactly 1, so a
    finished run's last strain is its configured one.
    """
    return strain >= target


@dataclasses.dataclass(frozen=True)
class TissueConfig:
    """Where the tissue comes from: a mesh stem, a geometry file to mesh, or an image to segment."""

    mesh: pathlib.Path | None = None
    geometry: pathlib.Path | None = None
    image: pathlib.Path | None = None
    pixel_size_um: float | None = None
    mesh_size_um: float | None = None


@dataclasses.dataclass(frozen=True)
class MaterialConfig:
    """Material state: moisture ω (fraction), red, wall density (kg/m³), the wall law and its
    inversion barrier (``barrier_j0`` None: the law's default; dolfdens.model.materials)."""

    moisture: float = 0.12
    red: float = 1.0
    density_kg_m3: float = 1500.0
    law: str = "hencky"
    barrier_j0: float | None = None
    barrier_factor: float = 3.0
    cellwall: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class ProtocolConfig:
    """The densification protocol and its loading (docs/running.md)."""

    name: str = "P1"
    strain: float = 0.5
    amplitude_um: float = 0.0
    frequency_hz: float = 0.0
    tie_row_depth_um: float | None = None
    tie_friction: float = 0.5
    temperature_start_c: float = 0.0
    temperature_end_c: float = 15.0
    fluid_bulk_modulus_mpa: float = 1e-3
    fluid_thermal_expansion: float = -1000.0


@dataclasses.dataclass(frozen=True)
class NumericsConfig:
    """Step time (s), mass scaling, increment control, damping, contact penalty, output intervals."""

    #: s, or "auto" (the default): a multiple of the section's lowest natural period
    #: (dolfdens.protocols.step_time), so that a run of any section size is quasi-static; or
    #: "N periods": N of them
    step_time_s: float | str = "auto"
    mass_scaling: float = 1e12
    target_time_increment_s: float | None = None
    time_increment_s: float | None = None
    safety: float = 0.9
    mass_damping_per_s: float = 0.0
    bulk_viscosity: float = 0.06
    penalty_factor: float = 5.0
    outputs: int = 1000
    health_interval: int = 100
    energy_tolerance: float = 0.25
    checkpoint_outputs: int = 20
    retries: int = 20


@dataclasses.dataclass(frozen=True)
class OutputConfig:
    """What is written besides history.csv and summary.json."""

    field_frames: int = 50
    snapshot_strains: tuple[float, ...] = (0.1, 0.3, 0.5)
    plots: bool = True


#: The tables that define a run's model and its time stepping — what its results depend on. The
#: [output] table only chooses what is written besides (fields, snapshots, plots): a run may be
#: resumed, and a study's run folder or record kept, under another one.
MODEL_TABLES = ("tissue", "material", "protocol", "numerics")


@dataclasses.dataclass(frozen=True)
class RunConfig:
    tissue: TissueConfig
    material: MaterialConfig = dataclasses.field(default_factory=MaterialConfig)
    protocol: ProtocolConfig = dataclasses.field(default_factory=ProtocolConfig)
    numerics: NumericsConfig = dataclasses.field(default_factory=NumericsConfig)
    output: OutputConfig = dataclasses.field(default_factory=OutputConfig)
    source: str = "config"

    def to_dict(self) -> dict:
        """Plain data for summary.json."""
        def plain(value):
            if isinstance(value, pathlib.Path):
                return str(value)
            if isinstance(value, tuple):
                return list(value)
            return value
        return {name: {k: plain(v) for k, v in dataclasses.asdict(getattr(self, name)).items()}
                for name in ("tissue", "material", "protocol", "numerics", "output")}


def _toml_value(value, relative_to: pathlib.Path | None = None) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, relative_to) for v in value) + "]"
    if isinstance(value, pathlib.Path):
        value = value.resolve()
        if relative_to is not None:
            value = pathlib.Path(os.path.relpath(value, relative_to.resolve())).as_posix()
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_toml(config: RunConfig, relative_to: str | pathlib.Path | None = None) -> str:
    """The configuration as a TOML run file, with every value in the key's unit and absolute paths,
    or with ``relative_to`` (a folder) paths relative to it: a file that stays valid wherever the
    folder and the files it names move together (what a study's record keeps)."""
    relative_to = None if relative_to is None else pathlib.Path(relative_to)
    fields = {table: {f.name: f for f in dataclasses.fields(_CLASSES[table])} for table in _CLASSES}
    reverse = {table: {field: key for key, (field, _) in keys.items()} for table, keys in schema(pathlib.Path(".")).items()}
    lines = [f"# written by dolfdens {__import__('dolfdens').__version__} from {config.source}"]
    for table in _CLASSES:
        section = getattr(config, table)
        lines.append(f"\n[{table}]")
        for name in fields[table]:
            value = getattr(section, name)
            key = reverse[table].get(name)
            if value is None or key is None or (isinstance(value, dict) and not value):
                continue
            if key in _PROTOCOL_ONLY and config.protocol.name not in _PROTOCOL_ONLY[key]:
                continue
            if isinstance(value, dict):
                lines.append(f"[{table}.{key}]")
                lines.extend(f"{k} = {_toml_value(v, relative_to)}" for k, v in value.items())
                continue
            lines.append(f"{key} = {_toml_value(value, relative_to)}")
    return "\n".join(lines) + "\n"


# key in the file → (field name, parser)
def _path(base: pathlib.Path):
    def parse(value, key):
        if not isinstance(value, str) or not value:
            raise InputError(f"{key} = {value!r}: expected a file path")
        path = pathlib.Path(value)
        return path if path.is_absolute() else (base / path)
    return parse


def _positive(kind: str):
    def parse(value, key):
        number = parse_quantity(value, key, kind)
        if not number > 0:
            raise InputError(f"{key} = {value!r}: must be positive")
        return number
    return parse


def _nonnegative(kind: str):
    def parse(value, key):
        number = parse_quantity(value, key, kind)
        if number < 0:
            raise InputError(f"{key} = {value!r}: must not be negative")
        return number
    return parse


def _plain(kind: str):
    return lambda value, key: parse_quantity(value, key, kind)


def _number(lo: float | None = None, hi: float | None = None, integer: bool = False):
    def parse(value, key):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{key} = {value!r}: expected a number")
        if integer and int(value) != value:
            raise InputError(f"{key} = {value!r}: expected a whole number")
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise InputError(f"{key} = {value!r}: must lie in [{lo}, {hi}]")
        return int(value) if integer else float(value)
    return parse


def _choice(options):
    def parse(value, key):
        if value not in options:
            raise InputError(f"{key} = {value!r}: choose one of {', '.join(map(repr, options))}")
        return value
    return parse


def _moisture(value, key):
    omega = _fraction(value, key)
    units.check_moisture(omega)
    return omega


def _red(value, key):
    red = _fraction(value, key)
    units.check_red(red)
    return red


def _tie_friction(value, key):
    coefficient = _number()(value, key)
    if not coefficient > 0:
        raise InputError(f"{key} = {value!r}: a friction coefficient must be positive (inf: a tie without limit)")
    return coefficient


#: The value of ``numerics.step_time`` that chooses it from the section's lowest period (three of
#: them, :data:`dolfdens.protocols.step_time.LOWEST_PERIODS_PER_STEP`).
AUTO = "auto"
#: ``step_time = "N periods"``: N lowest natural periods of the section, for a step slower or faster
#: than "auto" in the section's own time (a check of how far the results depend on it).
_PERIODS = re.compile(r"^\s*([-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?)\s*periods?\s*$")


def step_time_periods(value: float | str) -> float | None:
    """The lowest periods per step a ``step_time`` setting asks for: N of ``"N periods"``, None for
    ``"auto"`` (the default number) and for a time in seconds."""
    match = _PERIODS.match(value) if isinstance(value, str) else None
    return float(match.group(1)) if match else None


def _step_time(value, key):
    if value == AUTO:
        return AUTO
    periods = step_time_periods(value)
    if periods is not None:
        if not 0.0 < periods < float("inf"):
            raise InputError(f"{key} = {value!r}: the number of lowest periods must be a positive, finite number")
        short = f"{periods:g}"
        return f"{short if float(short) == periods else repr(periods)} periods"  # written back without rounding
    try:
        return _positive("time")(value, key)
    except InputError as error:
        raise InputError(f"{error}; or \"{AUTO}\" (three lowest natural periods of the section) or "
                         "\"N periods\" (N of them)") from None


def _strain(value, key):
    strain = _fraction(value, key)
    if not 0.0 < strain < 1.0:
        raise InputError(f"{key} = {value!r}: a radial strain must lie in (0, 1); at 1 the plates would meet "
                         "and beyond it they would pass through each other")
    return strain


def parse_strains(value: Any, key: str) -> tuple[float, ...]:
    """A list of radial strains (fractions in (0, 1); each a number or a string such as ``"30%"``).

    Parameters
    ----------
    value
        The list as written in a run or study file.
    key
        How to name it in an error message (``"[output] snapshot_strains"``).

    Raises
    ------
    InputError
        When ``value`` is not a list, or a strain is not one or lies outside (0, 1).
    """
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{key} = {value!r}: expected a list of strains such as [0.1, 0.3, 0.5]")
    return tuple(_strain(v, f"{key}[{i}]") for i, v in enumerate(value))


def _boolean(value, key):
    if not isinstance(value, bool):
        raise InputError(f"{key} = {value!r}: expected true or false")
    return value


def _table(value, key):
    if not isinstance(value, dict):
        raise InputError(f"{key}: expected a table")
    return value


def schema(base: pathlib.Path) -> dict[str, dict[str, tuple[str, Any]]]:
    """The keys a run file may have: table → key in the file → (dataclass field, parser).

    A parser takes ``(value, key)`` — the value as written and its name for error messages — and
    returns the value in the field's unit (the unit the field's name ends in), or raises
    :class:`InputError`. Paths are read relative to ``base`` (the folder of the file).
    """
    return {
        "tissue": {"mesh": ("mesh", _path(base)), "geometry": ("geometry", _path(base)),
                   "image": ("image", _path(base)), "pixel_size": ("pixel_size_um", _positive("length")),
                   "mesh_size": ("mesh_size_um", _positive("length"))},
        "material": {"moisture": ("moisture", _moisture), "red": ("red", _red),
                     "density": ("density_kg_m3", _positive("density")),
                     "law": ("law", _choice(LAWS)),
                     "barrier_j0": ("barrier_j0", _number(0.01, 0.99)),
                     "barrier_factor": ("barrier_factor", _number(0.0, 1e3)),
                     "cellwall": ("cellwall", _table)},
        "protocol": {"name": ("name", _choice(PROTOCOLS)), "strain": ("strain", _strain),
                     "amplitude": ("amplitude_um", _nonnegative("length")),
                     "frequency": ("frequency_hz", _nonnegative("frequency")),
                     "tie_row_depth": ("tie_row_depth_um", _nonnegative("length")),
                     "tie_friction": ("tie_friction", _tie_friction),
                     "temperature_start": ("temperature_start_c", _plain("temperature")),
                     "temperature_end": ("temperature_end_c", _plain("temperature")),
                     "fluid_bulk_modulus": ("fluid_bulk_modulus_mpa", _positive("stress")),
                     "fluid_thermal_expansion": ("fluid_thermal_expansion", _plain("expansion"))},
        "numerics": {"step_time": ("step_time_s", _step_time), "mass_scaling": ("mass_scaling", _number(1.0)),
                     "target_time_increment": ("target_time_increment_s", _positive("time")),
                     "time_increment": ("time_increment_s", _positive("time")),
                     "safety": ("safety", _number(1e-3, 1.0)),
                     "mass_damping": ("mass_damping_per_s", _nonnegative("rate")),
                     "bulk_viscosity": ("bulk_viscosity", _number(0.0, 1.0)),
                     "penalty_factor": ("penalty_factor", _number(1e-3)),
                     "outputs": ("outputs", _number(1, 10 ** 6, integer=True)),
                     "health_interval": ("health_interval", _number(1, 10 ** 6, integer=True)),
                     "energy_tolerance": ("energy_tolerance", _number(0.0, 10.0)),
                     "checkpoint_outputs": ("checkpoint_outputs", _number(1, 10 ** 6, integer=True)),
                     "retries": ("retries", _number(0, 10 ** 4, integer=True))},
        "output": {"field_frames": ("field_frames", _number(0, 10 ** 5, integer=True)),
                   "snapshot_strains": ("snapshot_strains", parse_strains), "plots": ("plots", _boolean)},
    }


#: Keys that only make sense for some protocols.
_PROTOCOL_ONLY = {"strain": ("P1", "P2"), "amplitude": ("P2",), "frequency": ("P2",), "tie_row_depth": ("P1", "P2"),
                  "tie_friction": ("P1", "P2"),
                  "temperature_start": ("P3",), "temperature_end": ("P3",),
                  "fluid_bulk_modulus": ("P3",), "fluid_thermal_expansion": ("P3",)}

_CLASSES = {"tissue": TissueConfig, "material": MaterialConfig, "protocol": ProtocolConfig,
            "numerics": NumericsConfig, "output": OutputConfig}


def config_from_dict(data: dict, base: pathlib.Path = pathlib.Path("."), source: str = "config") -> RunConfig:
    """Validate a parsed run file; every refusal names the table, the key, the value and what is allowed."""
    tables = schema(pathlib.Path(base))
    unknown = sorted(set(data) - set(tables))
    if unknown:
        raise InputError(f"{source}: unknown table [{unknown[0]}]; the tables are {', '.join(tables)}")
    sections = {}
    for table, keys in tables.items():
        given = data.get(table, {})
        if not isinstance(given, dict):
            raise InputError(f"{source}: [{table}] must be a table")
        unknown = sorted(set(given) - set(keys))
        if table == "material" and "model" in unknown:
            raise InputError(f"{source}: [material] model is now called law (one of {', '.join(map(repr, LAWS))}; "
                             f"the default is 'hencky')")
        if unknown:
            raise InputError(f"{source}: unknown key {unknown[0]!r} in [{table}]; allowed: {', '.join(sorted(keys))}")
        values = {}
        for key, value in given.items():
            field, parse = keys[key]
            values[field] = parse(value, f"[{table}] {key}")
        sections[table] = values
    name = sections["protocol"].get("name", "P1")
    for key, allowed in _PROTOCOL_ONLY.items():
        if key in data.get("protocol", {}) and name not in allowed:
            raise InputError(f"{source}: [protocol] {key} applies to {' and '.join(allowed)} only, not {name}")
    tissue = sections["tissue"]
    sources = [k for k in ("mesh", "geometry", "image") if k in tissue]
    if len(sources) != 1:
        raise InputError(f"{source}: [tissue] needs exactly one of mesh, geometry or image (got "
                         f"{', '.join(sources) if sources else 'none'})")
    if "image" in tissue and "pixel_size_um" not in tissue:
        raise InputError(f"{source}: [tissue] image needs its pixel_size (µm per pixel)")
    if "pixel_size_um" in tissue and "image" not in tissue:
        raise InputError(f"{source}: [tissue] pixel_size applies to an image only")
    if "mesh_size_um" in tissue and "mesh" in tissue:
        raise InputError(f"{source}: [tissue] mesh_size applies to a geometry or an image, not to a ready mesh")
    for key in sources:
        path = tissue[key]
        # a mesh is a stem: its XDMF or msh file, or the recipe its first use makes it from
        exists = path.is_file() or (key == "mesh" and any(path.with_name(path.name + s).is_file()
                                                           for s in (".xdmf", ".msh", ".recipe.toml")))
        if not exists:
            raise InputError(f"{source}: [tissue] {key} = {str(path)!r} does not exist"
                             + (" (neither its .xdmf, its .msh nor a .recipe.toml)" if key == "mesh" else ""))
    if "cellwall" in sections["material"]:
        from dolfdens.micromechanics import CellWallParameters

        CellWallParameters.from_dict(sections["material"]["cellwall"])  # validates the overrides
    numerics = sections["numerics"]
    if "time_increment_s" in numerics and "target_time_increment_s" in numerics:
        raise InputError(f"{source}: [numerics] time_increment and target_time_increment exclude each other")
    protocol = sections["protocol"]
    if name == "P3" and protocol.get("temperature_end_c", 15.0) == protocol.get("temperature_start_c", 0.0):
        raise InputError(f"{source}: [protocol] temperature_end equals temperature_start: the fluid would not contract")
    return RunConfig(**{table: _CLASSES[table](**values) for table, values in sections.items()}, source=source)


def load_config(path: str | pathlib.Path) -> RunConfig:
    """Read and validate a TOML run file; relative paths in it are relative to the file."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"run configuration {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as error:
        raise InputError(f"{path}: not valid TOML ({error})") from None
    return config_from_dict(data, path.parent, str(path))
