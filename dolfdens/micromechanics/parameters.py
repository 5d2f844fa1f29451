"""Every number of the cell-wall model (docs/theory.md §2) in one dataclass, with the defaults of docs/theory.md §2.

A configuration (a JSON/TOML table, or a dict) overrides any of them; unknown keys, wrong types,
negative thicknesses and fractions that do not add up to 100 % are refused by name;
:func:`load_parameters` reads one from a file. Constituent
stiffnesses are written in GPa, as in docs/theory.md §2 and the literature; the library converts them once to
MPa (:meth:`CellWallParameters.constituent_stiffness_mpa`).
"""
from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any

import numpy as np

from dolfdens import units
from dolfdens.errors import InputError

#: Constituent names, in the order the composite is built.
CONSTITUENTS = ("cellulose", "hemicellulose", "lignin")

#: Moisture models: docs/theory.md §2's reading (sites occupied, u = ω_b/b) and the source read literally (u = ω_b^i).
MOISTURE_MODELS = ("sites", "literal")


@dataclasses.dataclass(frozen=True)
class Layer:
    """One layer (or ply) of the cell wall (docs/theory.md §2 layer table).

    Attributes
    ----------
    name
        ``"CML"``, ``"S1+"``, ``"S1-"``, ``"S2"``, ``"S3"`` by default.
    mfa_deg
        Microfibril angle to the longitudinal axis, degrees; ``None`` for random orientation (the CML).
        Positive turns the fibres from L towards the positive wall tangent, right-handed about the
        outward wall normal (see :mod:`dolfdens.micromechanics.cellwall`).
    thickness_um
        Thickness, µm; ``None`` for the layer that takes the rest of the wall (S2:
        ``t_S2 = t_wall − Σ other layers``).
    cellulose_pct, hemicellulose_pct, lignin_pct
        Volume fractions of the constituents, % (they add up to 100).
    """

    name: str
    mfa_deg: float | None
    thickness_um: float | None
    cellulose_pct: float
    hemicellulose_pct: float
    lignin_pct: float

    @property
    def is_random(self) -> bool:
        """True for the randomly oriented (isotropic after averaging) compound middle lamella."""
        return self.mfa_deg is None

    def fractions(self) -> tuple[float, float, float]:
        """Volume fractions (cellulose, hemicellulose, lignin) as numbers in [0, 1]."""
        return (self.cellulose_pct / 100.0, self.hemicellulose_pct / 100.0, self.lignin_pct / 100.0)

    def to_dict(self) -> dict:
        return {"mfa_deg": "random" if self.mfa_deg is None else self.mfa_deg,
                "thickness_um": "rest" if self.thickness_um is None else self.thickness_um,
                "cellulose_pct": self.cellulose_pct, "hemicellulose_pct": self.hemicellulose_pct,
                "lignin_pct": self.lignin_pct}


#: docs/theory.md §2 layer table: the S1 is two plies of ±60°, 0.125 µm each.
DEFAULT_LAYERS = (
    Layer("CML", None, 0.35, 12.0, 26.0, 62.0),
    Layer("S1+", 60.0, 0.125, 35.0, 30.0, 35.0),
    Layer("S1-", -60.0, 0.125, 35.0, 30.0, 35.0),
    Layer("S2", 15.0, None, 50.0, 27.0, 23.0),
    Layer("S3", 75.0, 0.035, 45.0, 35.0, 20.0),
)

_LAYER_KEYS = ("mfa_deg", "thickness_um", "cellulose_pct", "hemicellulose_pct", "lignin_pct")


@dataclasses.dataclass(frozen=True)
class CellWallParameters:
    """All parameters of the cell-wall micromechanics, docs/theory.md §2 values by default.

    Attributes
    ----------
    cellulose_gpa, hemicellulose_gpa, lignin_gpa
        Constituent stiffness, GPa, vector ``[C11, C22, C33, C44, C55, C66, C12, C13, C23]`` with
        1 = fibre direction, transversely isotropic about 1 (C22 = C33, C12 = C13, C55 = C66).
        C44 is not used: the transverse shear modulus is Hill's ``m = (C22 − C23)/2`` (docs/theory.md §2).
    cave_h, cave_a
        ``h`` and ``a`` of Cave's moisture factors α^H, α^L (docs/theory.md §2).
    bound_water_b
        ``b``: bound water at the fibre saturation point ω_FSP = 0.30 (mass fraction).
    bound_water_k
        ``k``: initial slope of the bound-water curve ω_b(ω).
    water_parts_lignin, water_parts_hemicellulose
        How bound water is shared: ω_b^L = ω_b·1/3.6 and ω_b^H = ω_b·2.6/3.6 by default.
    moisture_model
        ``"sites"`` (default; u = portion of sites holding water, u = ω_b/b) or ``"literal"``
        (u_b^i = ω_b^i, the source read literally; docs/theory.md §2 explains why it is not the default).
    layers
        The layer table (:data:`DEFAULT_LAYERS`). It must contain a randomly oriented ``"CML"`` and
        an ``"S2"`` whose thickness is the rest of the wall; other plies may be added or removed.
    """

    cellulose_gpa: tuple[float, ...] = (137.0, 27.0, 27.0, 6.6, 6.6, 6.6, 14.0, 14.0, 14.0)
    hemicellulose_gpa: tuple[float, ...] = (8.0, 4.0, 4.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0)
    lignin_gpa: tuple[float, ...] = (4.0, 4.0, 4.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0)
    cave_h: float = 6.0
    cave_a: float = 1.0
    bound_water_b: float = 0.2
    bound_water_k: float = 0.9
    water_parts_lignin: float = 1.0
    water_parts_hemicellulose: float = 2.6
    moisture_model: str = "sites"
    layers: tuple[Layer, ...] = DEFAULT_LAYERS

    def __post_init__(self):
        for name in CONSTITUENTS:
            _check_constituent(name, getattr(self, f"{name}_gpa"))
        for name in ("cave_h", "bound_water_b", "bound_water_k", "water_parts_lignin",
                     "water_parts_hemicellulose"):
            value = getattr(self, name)
            _check_number(name, value)
            if not value > 0:
                raise InputError(f"{name} = {value!r} must be positive")
        _check_number("cave_a", self.cave_a)
        if not self.cave_a > -1.0:
            raise InputError(f"cave_a = {self.cave_a!r} must be > −1 (Cave's factors divide by 1 + a)")
        if self.moisture_model not in MOISTURE_MODELS:
            raise InputError(f"moisture_model = {self.moisture_model!r}; allowed: {', '.join(MOISTURE_MODELS)}")
        _check_layers(self.layers)

    # -- access ---------------------------------------------------------------------------
    def layer(self, name: str) -> Layer:
        """The layer called ``name`` (InputError listing the layers when there is none)."""
        for layer in self.layers:
            if layer.name == name:
                return layer
        raise InputError(f"no layer {name!r}; the layer table has {', '.join(l.name for l in self.layers)}")

    @property
    def wall_layers(self) -> tuple[Layer, ...]:
        """The oriented layers that make the equivalent single layer (all but the CML), in table order."""
        return tuple(layer for layer in self.layers if not layer.is_random)

    @property
    def fixed_thickness_um(self) -> float:
        """t_CML + Σ fixed wall plies (µm): a wall must be thicker than this to leave room for the S2."""
        return float(sum(layer.thickness_um for layer in self.layers if layer.thickness_um is not None))

    def constituent_stiffness_mpa(self, name: str) -> np.ndarray:
        """Dry, intact 6 × 6 stiffness of a constituent in MPa (converted once from the GPa of docs/theory.md §2)."""
        from dolfdens.micromechanics.tensors import stiffness_from_vector

        if name not in CONSTITUENTS:
            raise InputError(f"unknown constituent {name!r}; allowed: {', '.join(CONSTITUENTS)}")
        return stiffness_from_vector(units.gpa_to_mpa(np.asarray(getattr(self, f"{name}_gpa"), dtype=float)))

    # -- configuration --------------------------------------------------------------------
    def to_dict(self) -> dict:
        """Plain dict (JSON-ready) of every parameter; :meth:`from_dict` reads it back."""
        out = {}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if field.name == "layers":
                out["layers"] = {layer.name: layer.to_dict() for layer in value}
            elif isinstance(value, tuple):
                out[field.name] = list(value)
            else:
                out[field.name] = value
        return out

    @classmethod
    def from_dict(cls, config: dict[str, Any] | None) -> "CellWallParameters":
        """The defaults (docs/theory.md §2) overridden by ``config``.

        Parameters
        ----------
        config
            Keys are the field names of this class. ``layers`` is either a mapping
            ``{name: {key: value}}`` that overrides keys of existing layers (and adds a layer when
            the name is new and every key is given), or a list of complete layer entries
            ``{"name", "mfa_deg", "thickness_um", "cellulose_pct", "hemicellulose_pct",
            "lignin_pct"}`` that replaces the table. ``mfa_deg = "random"`` (or null) marks the CML,
            ``thickness_um = "rest"`` (or null) the S2.

        Raises
        ------
        InputError
            Unknown key (named, with the allowed ones), wrong type, non-positive thickness,
            fractions not adding up to 100 %.
        """
        if config is None:
            return cls()
        if not isinstance(config, dict):
            raise InputError(f"cell-wall configuration must be a table of parameters, got {type(config).__name__}")
        allowed = [f.name for f in dataclasses.fields(cls)]
        unknown = [key for key in config if key not in allowed]
        if unknown:
            raise InputError(f"unknown cell-wall parameter {unknown[0]!r}; allowed: {', '.join(allowed)}")
        values = {}
        for key, value in config.items():
            if key == "layers":
                values[key] = _layers_from_config(value, cls.layers)
            elif key.endswith("_gpa"):
                if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != 9:
                    raise InputError(f"{key} must be a list of 9 stiffnesses in GPa "
                                     f"[C11, C22, C33, C44, C55, C66, C12, C13, C23], got {value!r}")
                for entry in value:
                    _check_number(key, entry)
                values[key] = tuple(float(v) for v in value)
            elif key == "moisture_model":
                if not isinstance(value, str):
                    raise InputError(f"moisture_model must be one of {', '.join(MOISTURE_MODELS)}, got {value!r}")
                values[key] = value
            else:
                _check_number(key, value)
                values[key] = float(value)
        return cls(**values)


def load_parameters(path: str | pathlib.Path | None, moisture_model: str | None = None) -> CellWallParameters:
    """:class:`CellWallParameters` from a JSON or TOML file (the defaults without one).

    Parameters
    ----------
    path
        A file whose table :meth:`CellWallParameters.from_dict` reads: TOML when its suffix is
        ``.toml``, JSON otherwise; its table may sit in a ``[cellwall]`` section (when that is all
        the file holds). None: the defaults.
    moisture_model
        Overrides ``moisture_model`` of the file (one of :data:`MOISTURE_MODELS`); None keeps it.

    Raises
    ------
    FileNotFoundError
        The file is not there.
    InputError
        The file cannot be parsed, or its table is refused by :meth:`CellWallParameters.from_dict`.
    """
    table = {}
    if path is not None:
        path = pathlib.Path(path)
        text = path.read_text()
        try:
            if path.suffix.lower() == ".toml":
                import tomllib

                table = tomllib.loads(text)
            else:
                table = json.loads(text)
        except ValueError as error:
            raise InputError(f"cannot read cell-wall configuration {path}: {error}") from None
        if isinstance(table, dict) and "cellwall" in table and len(table) == 1:
            table = table["cellwall"]  # allow a [cellwall] section
    if moisture_model is not None:
        table = {**table, "moisture_model": moisture_model}
    return CellWallParameters.from_dict(table)


def _check_number(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(value):
        raise InputError(f"{name} must be a finite number, got {value!r}")


def _check_constituent(name: str, vector) -> None:
    """A constituent must be transversely isotropic about its fibre axis with positive Hill moduli."""
    key = f"{name}_gpa"
    if len(vector) != 9:
        raise InputError(f"{key} needs 9 entries [C11, C22, C33, C44, C55, C66, C12, C13, C23], got {len(vector)}")
    for v in vector:
        _check_number(key, v)
    c11, c22, c33, _c44, c55, c66, c12, c13, c23 = (float(v) for v in vector)
    scale = max(abs(float(v)) for v in vector)
    for a, b, label in ((c22, c33, "C22 = C33"), (c12, c13, "C12 = C13"), (c55, c66, "C55 = C66")):
        if abs(a - b) > 1e-9 * scale:
            raise InputError(f"{key} = {list(vector)} is not transversely isotropic about the fibre axis 1 "
                             f"(needs {label})")
    k, m, p = (c22 + c23) / 2.0, (c22 - c23) / 2.0, c55
    if not (k > 0 and m > 0 and p > 0 and c11 - c12 ** 2 / k > 0):
        raise InputError(f"{key} = {list(vector)} is not positive definite (Hill moduli k = {k:g}, m = {m:g}, "
                         f"p = {p:g}, n − l²/k = {c11 - c12 ** 2 / k if k else float('nan'):g} must be > 0)")


def _check_layer(layer: Layer) -> None:
    where = f"layer {layer.name!r}"
    if layer.mfa_deg is not None:
        _check_number(f"{where} mfa_deg", layer.mfa_deg)
    if layer.thickness_um is not None:
        _check_number(f"{where} thickness_um", layer.thickness_um)
        if not layer.thickness_um > 0:
            raise InputError(f"{where}: thickness_um = {layer.thickness_um!r} µm must be positive")
    fractions = (layer.cellulose_pct, layer.hemicellulose_pct, layer.lignin_pct)
    for label, value in zip(("cellulose_pct", "hemicellulose_pct", "lignin_pct"), fractions):
        _check_number(f"{where} {label}", value)
        if value < 0:
            raise InputError(f"{where}: {label} = {value!r} % must not be negative")
    if abs(sum(fractions) - 100.0) > 1e-6:
        raise InputError(f"{where}: volume fractions cellulose + hemicellulose + lignin = "
                         f"{' + '.join(f'{v:g}' for v in fractions)} = {sum(fractions):g} %, must be 100 %")
    if layer.cellulose_pct + layer.hemicellulose_pct <= 0:
        raise InputError(f"{where}: cellulose + hemicellulose must be > 0 % (the microfibril aggregate)")


def _check_layers(layers) -> None:
    if not isinstance(layers, tuple) or not all(isinstance(layer, Layer) for layer in layers):
        raise InputError("layers must be a tuple of Layer")
    names = [layer.name for layer in layers]
    duplicated = sorted({n for n in names if names.count(n) > 1})
    if duplicated:
        raise InputError(f"layer names must be unique; repeated: {', '.join(duplicated)}")
    for layer in layers:
        _check_layer(layer)
    by_name = {layer.name: layer for layer in layers}
    if "CML" not in by_name or not by_name["CML"].is_random or by_name["CML"].thickness_um is None:
        raise InputError("the layer table needs a 'CML' with mfa_deg = 'random' and a thickness in µm")
    random = [layer.name for layer in layers if layer.is_random and layer.name != "CML"]
    if random:
        raise InputError(f"only the CML is randomly oriented; give an MFA in degrees to {', '.join(random)}")
    rest = [layer.name for layer in layers if layer.thickness_um is None]
    if rest != ["S2"]:
        raise InputError("exactly one layer, 'S2', takes the rest of the wall (thickness_um = 'rest'); "
                         f"the table has {rest or 'none'}")


def _layer_value(key: str, value, where: str):
    if key == "mfa_deg" and (value is None or value == "random"):
        return None
    if key == "thickness_um" and (value is None or value == "rest"):
        return None
    _check_number(f"{where} {key}", value)
    return float(value)


def _layers_from_config(value, defaults: tuple[Layer, ...]) -> tuple[Layer, ...]:
    if isinstance(value, dict):
        layers = {layer.name: layer for layer in defaults}
        for name, entry in value.items():
            if not isinstance(entry, dict):
                raise InputError(f"layers.{name} must be a table of {', '.join(_LAYER_KEYS)}, got {entry!r}")
            unknown = [key for key in entry if key not in _LAYER_KEYS]
            if unknown:
                raise InputError(f"unknown key {unknown[0]!r} in layers.{name}; allowed: {', '.join(_LAYER_KEYS)}")
            updates = {key: _layer_value(key, v, f"layers.{name}") for key, v in entry.items()}
            if name in layers:
                layers[name] = dataclasses.replace(layers[name], **updates)
            else:
                missing = [key for key in _LAYER_KEYS if key not in entry]
                if missing:
                    raise InputError(f"new layer {name!r} needs every key; missing {', '.join(missing)} "
                                     f"(existing layers: {', '.join(layers)})")
                layers[name] = Layer(name=name, **updates)
        return tuple(layers.values())
    if isinstance(value, (list, tuple)):
        out = []
        for i, entry in enumerate(value):
            keys = ("name",) + _LAYER_KEYS
            if not isinstance(entry, dict) or sorted(entry) != sorted(keys):
                raise InputError(f"layers[{i}] must have exactly the keys {', '.join(keys)}, got {entry!r}")
            if not isinstance(entry["name"], str):
                raise InputError(f"layers[{i}].name must be a string, got {entry['name']!r}")
            out.append(Layer(name=entry["name"], **{key: _layer_value(key, entry[key], f"layers[{i}]")
                                                     for key in _LAYER_KEYS}))
        return tuple(out)
    raise InputError(f"layers must be a table {{name: {{key: value}}}} or a list of layers, got {value!r}")
