"""Muscle parameters and coordinates read from an OpenSim ``.osim`` model, without OpenSim.

Only the XML is read (``xml.etree.ElementTree``): no geometry, no paths, no dynamics. Both the
OpenSim 3 layout (``BodySet/.../Joint/<Type>/CoordinateSet/objects/Coordinate``, muscles with
``<isDisabled>``) and the OpenSim 4 layout (``JointSet/objects/<Type>/coordinates/Coordinate``,
muscles with ``<appliesForce>``) are understood.

Muscles
-------
Any object in the model's ``ForceSet`` whose type name ends in ``Muscle`` (Thelen2003Muscle,
Millard2012EquilibriumMuscle, DeGrooteFregly2016Muscle, ...) or that has the three required
properties ``max_isometric_force``, ``optimal_fiber_length`` and ``tendon_slack_length`` is a
muscle. Those three must be present and positive. ``pennation_angle_at_optimal`` and
``max_contraction_velocity`` take OpenSim's defaults (0 rad and 10 optimal lengths per second)
when absent; :attr:`OsimModel.defaulted_properties` lists where that happened. The maximal
contraction velocity in :class:`Muscle` is in m/s: ``max_contraction_velocity x lM0``.
``tendon_stiffness`` is left None (the solver chooses its default). A ForceSet kept in a file
of its own (``<ForceSet file="forces.xml"/>``) is read from that file, relative to the model's
folder, as OpenSim reads it; so is any other object kept that way (a JointSet, BodySet,
ConstraintSet, an OpenSim 3 joint's CoordinateSet, ...), nested includes too, every path
relative to the model's folder. OpenSim 4.6 itself loads an OpenSim 4 model's sets kept that
way, but not an OpenSim 3 model's (its update to the 4.0 format drops them; checked on
gait2392): :func:`opensim3_model_inlined` gives such a model as one document, which the muscle
analysis hands to OpenSim instead.

Coordinate motion types
-----------------------
OpenSim 3 files state ``<motion_type>``; it is used as written. For OpenSim 4 files the type is
derived from the joint as OpenSim 4 does: in a CustomJoint a coordinate is ``rotational`` if
some rotation axis is a linear function of slope +-1 of that coordinate alone, else
``translational`` if some translation axis is, else ``coupled`` (e.g. a patella coordinate
driving splines); Pin/Universal/Ball/Gimbal/Ellipsoid joints are rotational, Slider joints
translational, Planar/Free joints rotational for their rotations and translational for their
translations. A coordinate in a joint type not known here gets ``unknown``.
"""

from __future__ import annotations

import math
import os
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from muscle_redundancy.problem.muscles import Muscle

__all__ = [
    "CoordinateInfo",
    "OsimModel",
    "OsimModelError",
    "read_osim_model",
    "read_osim_muscles",
]

KNOWN_MUSCLE_TYPES = (
    "Thelen2003Muscle",
    "Millard2012EquilibriumMuscle",
    "Millard2012AccelerationMuscle",
    "DeGrooteFregly2016Muscle",
    "RigidTendonMuscle",
    "Schutte1993Muscle_Deprecated",
    "Delp1990Muscle_Deprecated",
)
# Forces that are known not to be muscles: skipped without a warning (listed in other_forces).
# Path actuators (a McKibben pneumatic actuator of an exoskeleton, say) are not Muscles to
# OpenSim either: its muscle analysis does not report them, whatever properties they hold.
KNOWN_NON_MUSCLE_TYPES = (
    "PathActuator",
    "McKibbenActuator",
    "CoordinateActuator",
    "ActivationCoordinateActuator",
    "PointActuator",
    "TorqueActuator",
    "BodyActuator",
    "PointToPointActuator",
    "CoordinateLimitForce",
    "ExpressionBasedCoordinateForce",
    "ExpressionBasedPointToPointForce",
    "ExpressionBasedBushingForce",
    "SpringGeneralizedForce",
    "PointToPointSpring",
    "BushingForce",
    "ElasticFoundationForce",
    "HuntCrossleyForce",
    "SmoothSphereHalfSpaceForce",
    "PrescribedForce",
    "ExternalForce",
    "PathSpring",
    "Ligament",
)
_REQUIRED = ("max_isometric_force", "optimal_fiber_length", "tendon_slack_length")
_OPENSIM_DEFAULTS = {"pennation_angle_at_optimal": 0.0, "max_contraction_velocity": 10.0}
_ROTATIONAL_JOINTS = ("PinJoint", "UniversalJoint", "BallJoint", "GimbalJoint", "EllipsoidJoint")


class OsimModelError(ValueError):
    """An .osim file that cannot be read, or a muscle with unusable parameters."""


@dataclass(frozen=True)
class CoordinateInfo:
    """One generalized coordinate of the model.

    Attributes
    ----------
    name: the coordinate name.
    joint: the name of the joint that owns it.
    joint_type: the joint's XML type (CustomJoint, PinJoint, ...).
    motion_type: 'rotational' (value in rad), 'translational' (m), 'coupled' or 'unknown'
        (see the module docstring).
    default_value: default value (rad or m).
    range: (min, max) (rad or m), or None if absent.
    locked: ``<locked>true</locked>``.
    clamped: ``<clamped>true</clamped>``.
    has_coupler_constraint: the coordinate is the dependent coordinate of an enforced
        CoordinateCouplerConstraint (its value follows other coordinates).
    coupler_independent_coordinates: the coordinates it follows in that case, else ().
    """

    name: str
    joint: str
    joint_type: str
    motion_type: str
    default_value: float
    range: tuple[float, float] | None
    locked: bool
    clamped: bool = False
    has_coupler_constraint: bool = False
    coupler_independent_coordinates: tuple[str, ...] = ()

    @property
    def is_angle(self) -> bool:
        """Whether the value is an angle (rad), i.e. converted when a file is in degrees."""
        return self.motion_type == "rotational"


@dataclass
class OsimModel:
    """What this package needs from an .osim model.

    Attributes
    ----------
    path: the file.
    name: the Model's name attribute.
    opensim_version: the ``<OpenSimDocument Version=...>`` attribute as an int (e.g. 30000,
        40500), or None if absent.
    muscles: the enabled muscles, in file order.
    muscle_types: muscle name -> XML type (e.g. 'Thelen2003Muscle').
    tendon_strain_at_one_norm_force: muscle name -> tendon strain at isometric force where the
        file gives it (DeGrooteFregly2016Muscle ``tendon_strain_at_one_norm_force``, Millard
        ``TendonForceLengthCurve/strain_at_one_norm_force``, Thelen ``FmaxTendonStrain``).
    activation_time_constants_s: muscle name -> (activation, deactivation) time constants in
        seconds where the file gives both (``activation_time_constant``,
        ``deactivation_time_constant``).
    coordinates: coordinate name -> :class:`CoordinateInfo`, in file order.
    disabled_muscles: muscles skipped because disabled (isDisabled / appliesForce=false).
    rigid_tendon_muscles: muscles whose ``ignore_tendon_compliance`` is true, and
        RigidTendonMuscles (their tendons rigid in OpenSim's muscle).
    other_forces: name -> type of the ForceSet objects that are not muscles.
    defaulted_properties: muscle name -> properties absent from the file that took OpenSim's
        default (pennation_angle_at_optimal 0, max_contraction_velocity 10).
    other_constraints: the enforced constraints of the ConstraintSet other than coordinate
        couplers, as 'Type name' (e.g. closed loops, which OpenSim's assembly satisfies).
    """

    path: Path
    name: str
    opensim_version: int | None
    muscles: list[Muscle]
    muscle_types: dict[str, str]
    tendon_strain_at_one_norm_force: dict[str, float]
    coordinates: dict[str, CoordinateInfo]
    activation_time_constants_s: dict[str, tuple[float, float]] = field(default_factory=dict)
    disabled_muscles: tuple[str, ...] = ()
    rigid_tendon_muscles: tuple[str, ...] = ()
    other_forces: dict[str, str] = field(default_factory=dict)
    defaulted_properties: dict[str, tuple[str, ...]] = field(default_factory=dict)
    other_constraints: tuple[str, ...] = ()

    @property
    def muscle_names(self) -> tuple[str, ...]:
        """The names of the enabled muscles, in file order."""
        return tuple(m.name for m in self.muscles)

    def muscle(self, name: str) -> Muscle:
        """One muscle by name (KeyError listing the muscles if absent)."""
        for m in self.muscles:
            if m.name == name:
                return m
        raise KeyError(
            f"model {str(self.path)!r} has no enabled muscle {name!r}; "
            f"its muscles are: {', '.join(self.muscle_names)}"
        )


def _bool(text: str | None) -> bool | None:
    if text is None:
        return None
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    return None


def _floats(text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(x) for x in text.split()]
    except ValueError:
        return None


def _parse(path: Path, what: str = "model file", named_by: str | None = None) -> ET.Element:
    """The XML root of ``path``; ``named_by``: the file that includes it, for the messages."""
    by = f" (named by {named_by})" if named_by else ""
    if not path.is_file():
        raise OsimModelError(f"{what} {str(path)!r}{by} does not exist; check the path.")
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        line, column = exc.position
        raise OsimModelError(
            f"{what} {str(path)!r}{by} is not well-formed XML (line {line}, column {column}: "
            f"{exc}); fix the file there, or re-save the model from OpenSim."
        ) from None


def _muscle_is_disabled(elem: ET.Element) -> bool:
    disabled = _bool(elem.findtext("isDisabled")) is True
    return disabled or _bool(elem.findtext("appliesForce")) is False


_TIME_CONSTANTS = ("activation_time_constant", "deactivation_time_constant")


def _tendon_strain(elem: ET.Element, kind: str) -> float | None:
    candidates = []
    if kind.startswith("Thelen"):
        candidates.append(elem.findtext("FmaxTendonStrain"))
    candidates.append(elem.findtext("tendon_strain_at_one_norm_force"))
    curve = elem.find("TendonForceLengthCurve")
    if curve is not None:
        inner = curve.find(".//strain_at_one_norm_force")
        if inner is not None:
            candidates.append(inner.text)
    for text in candidates:
        values = _floats(text)
        if values and len(values) == 1:
            return values[0]
    return None


def _read_muscle(
    path: Path, elem: ET.Element, kind: str, document: str = "model file"
) -> tuple[Muscle, tuple[str, ...]]:
    name = elem.get("name") or "<unnamed>"
    where = f"{document} {str(path)!r}, muscle {name!r} ({kind})"
    values: dict[str, float] = {}
    defaulted = []
    for prop in (*_REQUIRED, *_OPENSIM_DEFAULTS):
        text = elem.findtext(prop)
        if text is None or not text.strip():
            if prop in _OPENSIM_DEFAULTS:
                values[prop] = _OPENSIM_DEFAULTS[prop]
                defaulted.append(prop)
                continue
            raise OsimModelError(
                f"{where}: the property <{prop}> is missing; add it to the muscle in the model "
                "(or disable the muscle)."
            )
        parsed = _floats(text)
        if not parsed or len(parsed) != 1 or not math.isfinite(parsed[0]):
            raise OsimModelError(
                f"{where}: <{prop}> is {text.strip()!r}, not a finite number; fix it in the model."
            )
        values[prop] = parsed[0]
    for prop in (*_REQUIRED, "max_contraction_velocity"):
        if not values[prop] > 0:
            raise OsimModelError(
                f"{where}: <{prop}> is {values[prop]!r}, but it must be positive; fix it in the "
                "model (or disable the muscle)."
            )
    alpha = values["pennation_angle_at_optimal"]
    if not 0 <= alpha < math.pi / 2:
        raise OsimModelError(
            f"{where}: <pennation_angle_at_optimal> is {alpha!r} rad, but it must be in "
            "[0, pi/2); fix it in the model."
        )
    lm0 = values["optimal_fiber_length"]
    muscle = Muscle(
        name=name,
        max_isometric_force_N=values["max_isometric_force"],
        optimal_fiber_length_m=lm0,
        tendon_slack_length_m=values["tendon_slack_length"],
        pennation_angle_at_optimal_rad=alpha,
        max_contraction_velocity_m_per_s=values["max_contraction_velocity"] * lm0,
        tendon_stiffness=None,
    )
    return muscle, tuple(defaulted)


#: What each set holds, for the messages about a set kept in a file of its own.
_SET_CONTENTS = {
    "ForceSet": "the muscles",
    "JointSet": "the joints and their coordinates",
    "BodySet": "the bodies (and, in OpenSim 3 models, the joints and coordinates)",
    "ConstraintSet": "the constraints",
    "CoordinateSet": "coordinates",
}
#: Includes nested deeper than this are taken for a cycle.
_MAX_INCLUDE_DEPTH = 16


def _model_element(root: ET.Element) -> ET.Element | None:
    model = root.find("Model")
    if model is None and root.tag == "Model":
        model = root
    return model


def _included(element: ET.Element, model_path: Path, named_in: Path) -> tuple[ET.Element, Path]:
    """The object that ``element`` (``<JointSet file="JointSet.xml"/>``, in the file
    ``named_in``) reads from its file, as OpenSim reads a model's sets: the path relative to
    the model's folder, and the file's object used even if ``element`` has some content
    inline; with the file that holds it."""
    included = (element.get("file") or "").strip()
    tag = element.tag
    holds = _SET_CONTENTS.get(tag, "its contents")
    source = model_path.parent / included
    where = f"{'model' if named_in == model_path else 'included'} file {str(named_in)!r}"
    if not source.is_file():
        problem = "is a folder" if source.is_dir() else "does not exist"
        slash = (" (write the path with '/', which works on every system)"
                 if "\\" in included and "/" not in included else "")
        raise OsimModelError(
            f"{where} reads its {tag} ({holds}) from the file {included!r}, but "
            f"{str(source)!r} {problem}{slash}; put that file at {str(source)!r} (paths are "
            f"relative to the model's folder), or inline the {tag} in the model."
        )
    inner = _parse(source, f"{tag} file", named_by=where)
    found = inner if inner.tag == tag else next(inner.iter(tag), None)
    if found is None:
        raise OsimModelError(
            f"{tag} file {str(source)!r}, named by {where}, holds no <{tag}>; give the file "
            f"OpenSim saved, or inline the {tag} in the model."
        )
    return found, source


def _inline_includes(
    parent: ET.Element, model_path: Path, named_in: Path, chain: tuple[Path, ...] = ()
) -> dict[int, Path]:
    """Replace, in the tree under ``parent``, every object kept in a file of its own by that
    file's object (nested includes too, their paths also relative to the model's folder);
    returns the file that holds each replaced object (by ``id`` of its element)."""
    sources: dict[int, Path] = {}
    for index, child in enumerate(list(parent)):
        if not (child.get("file") or "").strip():
            sources.update(_inline_includes(child, model_path, named_in, chain))
            continue
        found, source, found_chain = child, named_in, chain
        while (found.get("file") or "").strip():  # an included object may name a file again
            found, source = _included(found, model_path, source)
            if source in found_chain or len(found_chain) >= _MAX_INCLUDE_DEPTH:
                raise OsimModelError(
                    f"model file {str(model_path)!r}: its included files include each other "
                    f"in a cycle ({' -> '.join(str(c) for c in (*found_chain, source))}); "
                    f"inline the {child.tag} in the model."
                )
            found_chain = (*found_chain, source)
        parent.remove(child)
        parent.insert(index, found)
        sources[id(found)] = source
        sources.update(_inline_includes(found, model_path, source, found_chain))
    return sources


#: the first version number of OpenSim 4's model format
OPENSIM4_VERSION = 40000
#: the version OpenSim gives a file whose root is not <OpenSimDocument> (older than the wrapper)
BARE_DOCUMENT_VERSION = 10500


def document_version(path: str | os.PathLike) -> int | None:
    """The format version of the OpenSim XML file ``path`` as OpenSim reads it: the ``Version``
    of its ``<OpenSimDocument>``, or 10500 for another root element; None for a file that
    cannot be read or parsed, or a Version that is not a number. Reads only the first tag."""
    try:
        for _, element in ET.iterparse(path, events=("start",)):
            if element.tag != "OpenSimDocument":
                return BARE_DOCUMENT_VERSION
            try:
                return int(element.get("Version", ""))
            except ValueError:
                return None
    except (OSError, ET.ParseError):
        return None
    return None


def opensim3_model_inlined(path: str | os.PathLike) -> bytes | None:
    """The model file ``path`` as one XML document, every object it reads from a file of its
    own (``<BodySet file="BodySet.xml"/>``, nested ones too) put in its place, when the model is
    older than OpenSim 4's format (``Version`` below 40000, or no ``<OpenSimDocument>``) and
    reads any; None otherwise, and for a file OpenSim will report on itself (unreadable, not
    XML, no usable Version).

    OpenSim 4.6 updates an older model to its own format as it loads it, and that update drops
    the objects kept in files of their own (gait2392 with its BodySet, ForceSet or a joint's
    CoordinateSet in a file fails to load), but it loads the same model inlined. An OpenSim 4
    model's includes OpenSim reads itself. Raises :class:`OsimModelError` as
    :func:`read_osim_model` does for a missing or malformed included file, and for an included
    file in another version than the model's (OpenSim updates each file from its own version,
    which one document cannot keep).
    """
    path = Path(path)
    version = document_version(path)
    if version is None or version >= OPENSIM4_VERSION:
        return None
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return None
    model = _model_element(root)
    sources = _inline_includes(model, path, path) if model is not None else {}
    if not sources:
        return None
    versions = {source: document_version(source) for source in dict.fromkeys(sources.values())}
    others = {source: v for source, v in versions.items() if v != version}
    if others:
        listed = ", ".join(f"{str(source)!r} (version {v})" for source, v in others.items())
        raise OsimModelError(
            f"model file {str(path)!r} is in OpenSim's format version {version} but includes "
            f"files in another one: {listed} (a file without <OpenSimDocument> counts as "
            f"{BARE_DOCUMENT_VERSION}). OpenSim 4 cannot load an older model's includes, and "
            "they can only be inlined in one version: save each included file as "
            f'<OpenSimDocument Version="{version}"> around its object, or inline the objects '
            "in the model."
        )
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _force_set_objects(
    model: ET.Element | None, path: Path, sources: dict[int, Path]
) -> tuple[list[ET.Element], Path]:
    """The ForceSet's objects and the file that holds them: the model file, or the file its
    ``<ForceSet file="forces.xml"/>`` names (``sources``: see :func:`_inline_includes`)."""
    force_set = model.find("ForceSet") if model is not None else None
    if force_set is None:
        return [], path
    objs = force_set.find("objects")
    return (list(objs) if objs is not None else []), sources.get(id(force_set), path)


def _is_muscle(elem: ET.Element) -> bool:
    if elem.tag in KNOWN_MUSCLE_TYPES or elem.tag.endswith("Muscle"):
        return True
    if elem.tag in KNOWN_NON_MUSCLE_TYPES:
        return False
    return all(elem.find(p) is not None for p in _REQUIRED)


def _axis_is_identity(axis: ET.Element) -> bool:
    """A TransformAxis whose function is linear with slope +-1 (of one coordinate)."""
    lin = axis.find(".//LinearFunction")
    if lin is None:
        return False
    coefs = _floats(lin.findtext("coefficients"))
    return bool(coefs) and math.isclose(abs(coefs[0]), 1.0)


def _derive_motion_types(joint: ET.Element, names: list[str]) -> dict[str, str]:
    kind = joint.tag
    if kind in _ROTATIONAL_JOINTS:
        return dict.fromkeys(names, "rotational")
    if kind == "SliderJoint":
        return dict.fromkeys(names, "translational")
    if kind == "PlanarJoint":  # rz, tx, ty
        return {n: ("rotational" if i == 0 else "translational") for i, n in enumerate(names)}
    if kind == "FreeJoint":  # 3 rotations then 3 translations
        return {n: ("rotational" if i < 3 else "translational") for i, n in enumerate(names)}
    if kind == "CustomJoint":
        result = {}
        axes = joint.findall("SpatialTransform/TransformAxis")
        for n in names:
            motion = "coupled"
            for prefix, label in (("rotation", "rotational"), ("translation", "translational")):
                for axis in axes:
                    coords = (axis.findtext("coordinates") or "").split()
                    if (axis.get("name") or "").startswith(prefix) and coords == [n]:
                        if _axis_is_identity(axis):
                            motion = label
                            break
                if motion != "coupled":
                    break
            result[n] = motion
        return result
    return dict.fromkeys(names, "unknown")


def _is_enforced(constraint: ET.Element) -> bool:
    """OpenSim 4's ``isEnforced`` (default true) and OpenSim 3's ``isDisabled``."""
    enforced = _bool(constraint.findtext("isEnforced"))
    disabled = _bool(constraint.findtext("isDisabled"))
    return enforced is not False and disabled is not True


def _other_constraints(root: ET.Element) -> tuple[str, ...]:
    found = []
    for constraint_set in root.iter("ConstraintSet"):
        for objects in constraint_set.findall("objects"):
            for constraint in objects:
                if constraint.tag != "CoordinateCouplerConstraint" and _is_enforced(constraint):
                    found.append(f"{constraint.tag} {constraint.get('name') or '<unnamed>'}")
    return tuple(found)


def _read_coordinates(root: ET.Element) -> dict[str, CoordinateInfo]:
    parents = {child: parent for parent in root.iter() for child in parent}

    couplers: dict[str, tuple[str, ...]] = {}
    for con in root.iter("CoordinateCouplerConstraint"):
        if not _is_enforced(con):
            continue
        dep = (con.findtext("dependent_coordinate_name") or "").strip()
        if dep:
            couplers[dep] = tuple((con.findtext("independent_coordinate_names") or "").split())

    joints: dict[ET.Element, list[ET.Element]] = {}
    for coord in root.iter("Coordinate"):
        node = parents.get(coord)
        while node is not None and not node.tag.endswith("Joint"):
            node = parents.get(node)
        if node is None:
            continue
        joints.setdefault(node, []).append(coord)

    out: dict[str, CoordinateInfo] = {}
    for joint, coords in joints.items():
        names = [c.get("name") or "" for c in coords]
        derived = _derive_motion_types(joint, names)
        for coord, name in zip(coords, names, strict=True):
            explicit = (coord.findtext("motion_type") or "").strip().lower()
            motion = (
                explicit
                if explicit in ("rotational", "translational", "coupled")
                else (derived[name])
            )
            default = _floats(coord.findtext("default_value"))
            rng = _floats(coord.findtext("range"))
            out[name] = CoordinateInfo(
                name=name,
                joint=joint.get("name") or "",
                joint_type=joint.tag,
                motion_type=motion,
                default_value=default[0] if default else 0.0,
                range=(rng[0], rng[1]) if rng and len(rng) == 2 else None,
                locked=bool(_bool(coord.findtext("locked"))),
                clamped=bool(_bool(coord.findtext("clamped"))),
                has_coupler_constraint=name in couplers,
                coupler_independent_coordinates=couplers.get(name, ()),
            )
    return out


def read_osim_model(path: str | os.PathLike) -> OsimModel:
    """Read muscles (parameters, types, tendon strain) and coordinates from an .osim file.

    Disabled muscles are skipped (listed in ``disabled_muscles``). Forces that are not muscles
    are skipped (listed in ``other_forces``), with a warning for types not known here.

    Raises :class:`OsimModelError` naming the file (and the muscle and property) for: a missing
    file, malformed XML (with the parser's line and column), no muscles, a muscle with a
    missing, non-numeric or non-positive parameter.
    """
    path = Path(path)
    root = _parse(path)
    version_text = root.get("Version")
    try:
        version = int(version_text) if version_text is not None else None
    except ValueError:
        version = None
    model = _model_element(root)
    model_name = (model.get("name") if model is not None else None) or path.stem

    muscles: list[Muscle] = []
    types: dict[str, str] = {}
    strains: dict[str, float] = {}
    time_constants: dict[str, tuple[float, float]] = {}
    disabled: list[str] = []
    rigid: list[str] = []
    others: dict[str, str] = {}
    unknown: dict[str, list[str]] = {}
    defaulted: dict[str, tuple[str, ...]] = {}
    sources = _inline_includes(model, path, path) if model is not None else {}
    forces, forces_file = _force_set_objects(model, path, sources)
    document = "model file" if forces_file == path else "ForceSet file"
    for elem in forces:
        name = elem.get("name") or "<unnamed>"
        if not _is_muscle(elem):
            others[name] = elem.tag
            if elem.tag not in KNOWN_NON_MUSCLE_TYPES:
                unknown.setdefault(elem.tag, []).append(name)
            continue
        if _muscle_is_disabled(elem):
            disabled.append(name)
            continue
        if name in types:
            raise OsimModelError(
                f"{document} {str(forces_file)!r}: two muscles are named {name!r}; rename one."
            )
        muscle, used_defaults = _read_muscle(forces_file, elem, elem.tag, document)
        muscles.append(muscle)
        types[name] = elem.tag
        strain = _tendon_strain(elem, elem.tag)
        if strain is not None:
            strains[name] = strain
        if elem.tag == "RigidTendonMuscle" or _bool(elem.findtext("ignore_tendon_compliance")):
            rigid.append(name)
        constants = [_floats(elem.findtext(p)) for p in _TIME_CONSTANTS]
        if all(c and len(c) == 1 and c[0] > 0 for c in constants):
            time_constants[name] = (constants[0][0], constants[1][0])
        if used_defaults:
            defaulted[name] = used_defaults
    for kind, names in unknown.items():
        warnings.warn(
            f"model file {str(path)!r}: skipped {len(names)} force(s) of type {kind!r} that are "
            f"not muscles ({', '.join(names[:5])}{', ...' if len(names) > 5 else ''}).",
            stacklevel=2,
        )
    if not muscles:
        extra = f" ({len(disabled)} disabled muscles were skipped)" if disabled else ""
        in_file = f" (read from {str(forces_file)!r})" if forces_file != path else ""
        raise OsimModelError(
            f"model file {str(path)!r} has no enabled muscles in its ForceSet{in_file}{extra}; "
            "use a model with muscles (Thelen2003Muscle, Millard2012EquilibriumMuscle, "
            "DeGrooteFregly2016Muscle, ...)."
        )
    return OsimModel(
        path=path,
        name=model_name,
        opensim_version=version,
        muscles=muscles,
        muscle_types=types,
        tendon_strain_at_one_norm_force=strains,
        activation_time_constants_s=time_constants,
        coordinates=_read_coordinates(root),
        other_constraints=_other_constraints(root),
        disabled_muscles=tuple(disabled),
        rigid_tendon_muscles=tuple(rigid),
        other_forces=others,
        defaulted_properties=defaulted,
    )


def read_osim_muscles(path: str | os.PathLike) -> list[Muscle]:
    """The enabled muscles of an .osim model, in file order (see :func:`read_osim_model`)."""
    return read_osim_model(path).muscles
