"""One configuration for a real trial: files, coordinates, muscles, window, filtering, muscle
overrides, output and solver settings; read from TOML.

Example (``trial.toml``; relative paths are relative to the TOML file's folder)::

    name = "walking"
    model = "subject1.osim"
    motion = "Walking_IK.mot"            # inverse kinematics
    moments = "Walking_ID.sto"           # inverse dynamics, columns <coordinate>_moment
    muscle_analysis = "muscle_analysis"  # optional; else OpenSim computes lMT and moment arms
    coordinates = ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    # muscles = ["soleus_r", ...]        # optional; default: all muscles spanning them
    window_s = [0.6, 1.9]
    output = "results/walking"

    [filter]                             # zero-phase Butterworth low-pass
    cutoff_hz = 6                        # false switches filtering off
    order = 4
    moments_hz = false                   # per signal: lengths_hz, moment_arms_hz, moments_hz

    [overrides."soleus_r|gas*"]          # exact names or fnmatch patterns, '|' separated
    tendon_stiffness = 20

    [settings]                           # muscle_redundancy.problem.settings.Settings
    formulation = "F3"
    mesh_intervals = 100
"""

from __future__ import annotations

import difflib
import json
import math
import os
import tomllib
import typing
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from muscle_redundancy.merging import merge_layer, nest_dotted_keys, steps_at_clearing_tables
from muscle_redundancy.problem.settings import Settings

from .preprocessing import DEFAULT_CUTOFF_HZ, DEFAULT_MOMENT_ARM_THRESHOLD_M, TrialInputError

__all__ = [
    "PATH_FIELDS",
    "FilterConfig",
    "TrialConfig",
    "TrialInputError",
    "format_validation_error",
]

#: Fields holding file or folder paths (resolved against the configuration file's folder).
PATH_FIELDS = (
    "model",
    "motion",
    "moments",
    "muscle_analysis",
    "function_based_paths",
    "output",
    "cache_dir",
)
#: Of these, the trial's inputs.
INPUT_FIELDS = ("model", "motion", "moments", "function_based_paths", "muscle_analysis")

Cutoff = float | Literal["off"] | None


def _cutoff(value):
    off_words = ("off", "none", "no")
    if value is False or (isinstance(value, str) and value.strip().lower() in off_words):
        return "off"
    if value is True:
        raise ValueError("give a cutoff frequency in Hz, or false to switch the filter off")
    if isinstance(value, (int, float)) and not isinstance(value, bool) and value == 0:
        return "off"
    return value


class FilterConfig(BaseModel):
    """Zero-phase Butterworth low-pass of the inputs; per-signal cutoffs inherit ``cutoff_hz``.

    A cutoff of ``false`` (or ``"off"``, 0) switches that signal's filter off.
    """

    model_config = ConfigDict(extra="forbid")
    enabled: bool = True
    cutoff_hz: Cutoff = Field(DEFAULT_CUTOFF_HZ, description="Hz, for every signal")
    order: int = Field(4, ge=1, le=10, description="designed order (filtfilt doubles it)")
    lengths_hz: Cutoff = Field(None, description="muscle-tendon lengths (None: cutoff_hz)")
    moment_arms_hz: Cutoff = Field(None, description="moment arms (None: cutoff_hz)")
    moments_hz: Cutoff = Field(None, description="inverse-dynamics moments (None: cutoff_hz)")

    @field_validator("cutoff_hz", "lengths_hz", "moment_arms_hz", "moments_hz", mode="before")
    @classmethod
    def _normalize(cls, value):
        return _cutoff(value)

    @field_validator("cutoff_hz", "lengths_hz", "moment_arms_hz", "moments_hz")
    @classmethod
    def _positive(cls, value):
        if isinstance(value, float) and not (value > 0 and math.isfinite(value)):
            raise ValueError("a cutoff must be a positive finite number of Hz (or false to "
                             "switch it off)")
        return value

    def cutoff(self, signal: Literal["lengths", "moment_arms", "moments"]) -> float | None:
        """The cutoff in Hz for one signal, or None if it is not filtered."""
        if not self.enabled:
            return None
        value = getattr(self, f"{signal}_hz")
        if value is None:
            value = self.cutoff_hz
        return None if value in (None, "off") else float(value)

    def cutoff_setting(self, signal: Literal["lengths", "moment_arms", "moments"]) -> str:
        """The configuration key(s) that set one signal's cutoff, for a message saying what
        to change: its own key if given, else ``filter.cutoff_hz`` and its own key."""
        own = f"filter.{signal}_hz"
        if getattr(self, f"{signal}_hz") is not None:
            return own
        return f"filter.cutoff_hz (or {own} for this signal alone)"


class TrialConfig(BaseModel):
    """Everything a real-trial solve needs (see the module docstring for a TOML example)."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)
    #: the file this configuration was read from (None: built in Python)
    _source_file: Path | None = PrivateAttr(default=None)

    name: str | None = Field(None, description="label for results (default: the TOML file stem)")
    model: Path = Field(description=".osim model (muscle parameters)")
    motion: Path = Field(description="inverse kinematics .mot/.sto (coordinates)")
    moments: Path = Field(description="inverse dynamics .sto with <coordinate>_moment columns")
    muscle_analysis: Path | None = Field(
        None, description="OpenSim MuscleAnalysis output folder; None: computed by OpenSim"
    )
    muscle_analysis_prefix: str | None = Field(
        None, description="run name in the MuscleAnalysis folder, if it holds several runs"
    )
    function_based_paths: Path | None = Field(
        None, description="FunctionBasedPathSet .xml replacing the model's muscle paths"
    )
    function_based_paths_evaluation: Literal["auto", "opensim"] = Field(
        "auto",
        description="auto: this package evaluates the function-based paths when every one is "
        "a polynomial of independent coordinates (no OpenSim process; OpenSim's lengths and "
        "moment arms to rounding), OpenSim otherwise; opensim: always OpenSim's muscle analysis",
    )
    cache_dir: Path | None = Field(None, description="cache of OpenSim muscle analyses")
    muscle_analysis_max_rate_hz: float | None = Field(
        200.0,
        gt=0,
        description="Hz; OpenSim poses every k-th frame of a motion sampled faster than this "
        "(the largest k keeping at least this rate, and always the last frame) and cubic "
        "splines give the frames between (Rajagopal's 1 kHz walk, k = 5: lMT within 1e-7 m "
        "and moment arms within 6e-8 m of posing every frame); false (TOML) or None: pose "
        "every frame",
    )
    motion_in_degrees: bool | None = Field(
        None,
        description="whether the motion's angles are degrees; None: its inDegrees header "
        "(needed for files without one, such as the ultrasound example's IK files; against a "
        "file's own line, this wins, with a note)",
    )
    repeated_time_stamps: Literal["error", "keep-first"] = Field(
        "error",
        description="rows of the motion or moments file whose time stamp repeats the previous "
        "row's (RRA and some IK exports have them): error (the message names the first such "
        "line), or keep-first: the later rows are dropped, with a note naming the file, how "
        "many and whether their values differed (OpenSim's muscle analysis of the motion keeps "
        "the first row of each time too)",
    )
    coordinates: list[str] = Field(min_length=1, description="the coordinates (DOFs) to solve")
    muscles: list[str] | None = Field(
        None, description="muscles to use; None: every muscle spanning a chosen coordinate"
    )
    tendon_stiffness_from_model: bool = Field(
        False,
        description="give each muscle the kT of the model's own tendon strain at maximum "
        "isometric force (DeGrooteFregly2016 tendon_strain_at_one_norm_force, Millard "
        "strain_at_one_norm_force, Thelen FmaxTendonStrain) for the chosen curve set; False: "
        "every tendon the curve set's kT (the paper's 35) or settings.tendon_stiffness, with a "
        "note naming the muscles whose model says otherwise. overrides.<muscle>.tendon_stiffness "
        "still wins; settings.tendon_stiffness then applies to the muscles without a strain in "
        "the model",
    )
    moment_arm_threshold_m: float = Field(
        DEFAULT_MOMENT_ARM_THRESHOLD_M,
        gt=0,
        description="a muscle spans a coordinate if |moment arm| exceeds this at any frame",
    )
    window_s: tuple[float, float] | None = Field(
        None, description="(start, end) of the cycle to solve and report; None: all data"
    )
    filter: FilterConfig = Field(default_factory=FilterConfig)
    overrides: dict[str, dict[str, float | None]] = Field(
        default_factory=dict, description="{muscle pattern: {parameter: value}}"
    )
    output: Path | None = Field(None, description="results folder (default: <name>_results)")
    settings: Settings = Field(default_factory=Settings)

    @field_validator(*PATH_FIELDS, mode="before")
    @classmethod
    def _not_an_empty_path(cls, value):
        # an empty path would mean the current folder
        if isinstance(value, str) and not value.strip():
            raise ValueError("is an empty path; name the file or folder, or leave the key out")
        return value

    @field_validator("muscle_analysis_max_rate_hz", mode="before")
    @classmethod
    def _every_frame(cls, value):
        if value is False or (isinstance(value, str) and value.strip().lower() in (
                "off", "every-frame", "none")):
            return None
        if value is True:
            raise ValueError("give a rate in Hz, or false to pose every frame")
        return value

    @field_validator("coordinates", "muscles")
    @classmethod
    def _unique(cls, value):
        if value is None:
            return value
        repeated = sorted({v for v in value if value.count(v) > 1})
        if repeated:
            raise ValueError(f"names listed more than once: {repeated}")
        if any(not v.strip() for v in value):
            raise ValueError("empty name")
        return value

    @field_validator("muscles")
    @classmethod
    def _not_empty(cls, value):
        if value is not None and not value:
            raise ValueError(
                "an empty muscle list; leave 'muscles' out to select them automatically"
            )
        return value

    @field_validator("muscle_analysis_max_rate_hz", "moment_arm_threshold_m")
    @classmethod
    def _finite(cls, value, info: ValidationInfo):
        if value is not None and not math.isfinite(value):
            raise ValueError(f"{info.field_name} must be a finite number")
        return value

    @model_validator(mode="after")
    def _window(self) -> TrialConfig:
        if self.window_s is not None and not all(math.isfinite(t) for t in self.window_s):
            raise ValueError(
                f"window_s {list(self.window_s)}: the start and the end must be finite numbers "
                "of seconds (leave window_s out for all the data)"
            )
        if self.window_s is not None and not self.window_s[0] < self.window_s[1]:
            raise ValueError(f"window_s {list(self.window_s)}: the start must be before the end")
        return self

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> TrialConfig:
        """Read a TOML file; relative paths are resolved against its folder.

        Raises :class:`TrialInputError` naming the file (and the field) if the file is missing,
        is not valid TOML or does not validate.
        """
        path = Path(path)
        if path.is_dir():
            raise TrialInputError(
                f"configuration file {str(path)!r} is a folder; name the .toml file in it (or, "
                "for a results folder, its config.json)"
            )
        if not path.is_file():
            raise TrialInputError(
                f"configuration file {str(path)!r} does not exist; check the path"
            )
        try:
            with open(path, "rb") as handle:
                data = tomllib.load(handle)
        except tomllib.TOMLDecodeError as error:
            raise TrialInputError(
                f"configuration file {str(path)!r} is not valid TOML: {error}"
            ) from None
        except UnicodeDecodeError as error:
            raise TrialInputError(f"configuration file {str(path)!r}: {error}") from None
        return cls.from_dict(data, base_dir=Path(os.path.abspath(path)).parent, source=path)

    @classmethod
    def from_json(cls, path: str | os.PathLike) -> TrialConfig:
        """Read a JSON configuration (as written next to results as ``config.json``)."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as error:
            raise TrialInputError(f"configuration file {str(path)!r}: {error}") from None
        return cls.from_dict(data, base_dir=Path(os.path.abspath(path)).parent, source=path)

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrialConfig:
        """A .toml or .json configuration file."""
        return cls.from_json(path) if str(path).lower().endswith(".json") else cls.from_toml(path)

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], base_dir: str | os.PathLike | None = None, source=None
    ) -> TrialConfig:
        """Validate a dict; relative paths are resolved against ``base_dir`` (if given)."""
        data = dict(data)
        if base_dir is not None:
            base = Path(base_dir)
            for key in PATH_FIELDS:
                value = data.get(key)
                if isinstance(value, str) and value.strip():
                    p = Path(value).expanduser()
                    data[key] = str(p if p.is_absolute() else Path(os.path.normpath(base / p)))
        if source is not None and not data.get("name"):
            data["name"] = Path(source).stem
        try:
            config = cls.model_validate(data)
        except ValidationError as error:
            where = f"configuration file {str(source)!r}" if source else "configuration"
            raise TrialInputError(format_validation_error(error, where)) from None
        if source is not None:
            config._source_file = Path(os.path.abspath(source))
        return config

    # ------------------------------------------------------------------ helpers
    @property
    def trial_name(self) -> str:
        return self.name or Path(self.model).stem

    def input_paths(self) -> dict[str, Path]:
        """field -> path of each input file (or folder) this trial reads."""
        paths = {key: getattr(self, key) for key in INPUT_FIELDS}
        return {key: Path(value) for key, value in paths.items() if value is not None}

    def output_folder(self) -> Path:
        return Path(self.output) if self.output is not None else Path(f"{self.trial_name}_results")

    def with_changes(self, changes: dict[str, Any]) -> TrialConfig:
        """A validated copy with changes; dotted keys reach nested fields
        (``{"settings.solver.tolerance": 1e-4, "filter.cutoff_hz": 8}``), and a table given as
        a dict changes its section key by key (``{"settings": {"formulation": "F1"}}`` keeps
        the other settings), as a manifest's tables do. The changes are one layer: one that sets
        ``settings.mesh_interval_s`` clears ``settings.mesh_intervals`` and the other way round
        (see :func:`muscle_redundancy.merging.merge_layer`)."""
        data = self.model_dump(mode="json")
        for key in changes:
            current = data
            for part in key.split(".")[:-1]:
                current = current.get(part) if isinstance(current, dict) else None
                if current is not None and not isinstance(current, dict):
                    raise TrialInputError(f"option {key!r}: {part!r} is not a section")
        # tables key by key (an empty overrides / options table clears), and a layer giving
        # settings.mesh_interval_s clears settings.mesh_intervals (and the other way round);
        # a clearing table is a step of its own, so that keys after it fill the cleared table
        # (--set overrides={} --set overrides.gas_r.kT=30: only gas_r's)
        for step in steps_at_clearing_tables(changes):
            try:
                layer = nest_dotted_keys(step)
            except ValueError as error:
                raise TrialInputError(f"option {error}") from None
            data = merge_layer(data, layer, settings_at=("settings",))
        try:
            changed = TrialConfig.model_validate(data)
        except ValidationError as error:
            raise TrialInputError(
                format_validation_error(error, "the configuration with these options")
            ) from None
        changed._source_file = self._source_file
        return changed

    @property
    def source_file(self) -> Path | None:
        """The (absolute) file this configuration was read from; None if built in Python."""
        return self._source_file

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), indent=2)


def _model_in(annotation) -> type[BaseModel] | None:
    """The pydantic model an annotation holds (itself, or inside Optional, dict, list)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for argument in typing.get_args(annotation):
        found = _model_in(argument)
        if found is not None:
            return found
    return None


def _fields_beside(model: type[BaseModel], loc: tuple) -> list[str]:
    """The field names a configuration allows where ``loc``'s last part was found."""
    current = model
    for part in loc[:-1]:
        if current is None:
            return []
        if str(part) in current.model_fields:
            current = _model_in(current.model_fields[str(part)].annotation)
        # else a key or an index into a container of models (overrides."soleus_r"): stay
    return list(current.model_fields) if current is not None else []


def format_validation_error(
    error: ValidationError, where: str, model: type[BaseModel] | None = None
) -> str:
    """A pydantic error as one message naming each field (``settings.formulation``); an
    unknown field gets the close names of its section (``model``, default
    :class:`TrialConfig`, says what the sections hold)."""
    lines = []
    for item in error.errors():
        parts = tuple(p for p in item.get("loc", ()) if not str(p).startswith("function-"))
        loc = ".".join(str(p) for p in parts)
        message = item.get("msg", "invalid")
        if item.get("type") == "extra_forbidden":
            known = _fields_beside(model or TrialConfig, parts) if parts else []
            close = difflib.get_close_matches(str(parts[-1]), known, n=3) if parts else []
            message = (
                f"unknown field (did you mean {' or '.join(close)}?)"
                if close
                else "unknown field (check the spelling)"
            )
        elif item.get("type") == "missing":
            message = "required field is missing"
        value = item.get("input")
        shown = (
            ""
            if item.get("type") in ("missing",) or isinstance(value, dict)
            else (f" (got {value!r})")
        )
        if message.startswith("Value error, "):
            message = message[len("Value error, ") :]
        # a check of the whole configuration names its fields in its message
        lines.append(f"  field {loc!r}: {message}{shown}" if loc else f"  {message}")
    return f"{where} is invalid:\n" + "\n".join(lines)
