"""Node parameters from one schema in generate_parameter_library's YAML format.

A schema names each parameter with its ``type``, ``default_value``, ``description``, ``read_only``
and ``validation`` exactly as generate_parameter_library (PickNik) reads them; nested keys are the
parameter's dotted name::

    controller:                       # the schema's namespace (not part of the names)
      voltage_limit:
        type: double
        default_value: 10.0
        description: "command bound [V]"
        validation:
          bounds<>: [0.1, 10.0]
      pv:
        kp: {type: double, default_value: 15.5, description: "...", validation: {gt_eq<>: [0.0]}}

Why a loader of our own: generate_parameter_library's Python generator is not available to this
project (no ``ros-jazzy-generate-parameter-library-py`` wheel on the package index it installs
from: ``pip download ros-jazzy-generate-parameter-library-py --no-deps`` finds no distribution),
and upstream it generates its module at build time through ament_cmake's
``generate_parameter_module()``, which ament_python packages do not run. This module reads the same
format at run time and does what the generated module does: it declares every parameter (type,
default, description, read-only, the bounds as a range ``ros2 param describe`` shows) and checks
every value against the validation, so a set is refused with the reason and nothing changes. It
also writes the README's parameter tables.

Types: bool, int, double, string, bool_array, int_array, double_array, string_array. Validators:
``bounds<>`` [lo, hi], ``lt<>``, ``gt<>``, ``lt_eq<>``, ``gt_eq<>`` [v], ``one_of<>`` [[...]],
``fixed_size<>``, ``size_gt<>``, ``size_lt<>`` [n], ``not_empty<>`` [], ``unique<>`` [],
``element_bounds<>``, ``lower_element_bounds<>``, ``upper_element_bounds<>``. A double (or a
double array's element) must also be finite: a NaN passes every comparison.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

TYPES = (
    "bool", "int", "double", "string", "bool_array", "int_array", "double_array", "string_array",
)
LEAF_KEYS = {
    "type", "default_value", "description", "read_only", "validation", "additional_constraints",
}


class SchemaError(ValueError):
    """A schema that does not follow the format (raised when it is loaded)."""


def _is_seq(value: Any) -> bool:
    return (
        not isinstance(value, (str, bytes))
        and isinstance(value, Sequence)
        or type(value).__name__ == "array"
    )


def _type_error(kind: str, value: Any) -> str | None:
    """Why ``value`` is not of schema type ``kind`` (None when it is)."""
    def scalar(base: str, v: Any) -> bool:
        if base == "bool":
            return isinstance(v, bool)
        if base == "int":
            return isinstance(v, int) and not isinstance(v, bool)
        if base == "double":
            return isinstance(v, (int, float)) and not isinstance(v, bool)
        return isinstance(v, str)

    if kind.endswith("_array"):
        base = kind[:-len("_array")]
        if not _is_seq(value) or not all(scalar(base, v) for v in value):
            return f"must be a list of {base} values, got {value!r}"
        if base == "double" and not all(math.isfinite(float(v)) for v in value):
            return f"must be finite, got {list(value)!r}"
        return None
    if not scalar(kind, value):
        return f"must be a{'n' if kind == 'int' else ''} {kind}, got {value!r}"
    if kind == "double" and not math.isfinite(float(value)):
        return f"must be finite, got {value!r}"
    return None


def _plain(value: Any) -> str:
    if _is_seq(value):
        return "[" + ", ".join(_plain(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _check_validator(name: str, args: list, value: Any) -> str | None:
    """Why ``value`` fails validator ``name`` with ``args`` (None when it passes)."""
    if name == "bounds":
        lo, hi = args
        return None if lo <= value <= hi else f"must be in [{_plain(lo)}, {_plain(hi)}]"
    if name in ("lt", "gt", "lt_eq", "gt_eq"):
        (limit,) = args
        ok = {
            "lt": value < limit, "gt": value > limit, "lt_eq": value <= limit,
            "gt_eq": value >= limit,
        }[name]
        sign = {"lt": "<", "gt": ">", "lt_eq": "<=", "gt_eq": ">="}[name]
        return None if ok else f"must be {sign} {_plain(limit)}"
    if name == "one_of":
        (choices,) = args
        return (
            None if value in choices else f"must be one of {', '.join(_plain(c) for c in choices)}"
        )
    if name == "fixed_size":
        (n,) = args
        return None if len(value) == n else f"must have {n} values, got {len(value)}"
    if name == "size_gt":
        (n,) = args
        return None if len(value) > n else f"must have more than {n} values, got {len(value)}"
    if name == "size_lt":
        (n,) = args
        return None if len(value) < n else f"must have fewer than {n} values, got {len(value)}"
    if name == "not_empty":
        return None if len(value) > 0 else "must not be empty"
    if name == "unique":
        return None if len(set(value)) == len(value) else "must not repeat a value"
    if name == "element_bounds":
        lo, hi = args
        return (
            None
            if all(lo <= v <= hi for v in value)
            else f"values must be in [{_plain(lo)}, {_plain(hi)}]"
        )
    if name == "lower_element_bounds":
        (lo,) = args
        return None if all(v >= lo for v in value) else f"values must be >= {_plain(lo)}"
    if name == "upper_element_bounds":
        (hi,) = args
        return None if all(v <= hi for v in value) else f"values must be <= {_plain(hi)}"
    raise SchemaError(f"unknown validator {name}<>")


VALIDATORS = (
    "bounds", "lt", "gt", "lt_eq", "gt_eq", "one_of", "fixed_size", "size_gt", "size_lt",
    "not_empty", "unique", "element_bounds", "lower_element_bounds", "upper_element_bounds",
)


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter of a schema.

    Its dotted ``name``, ``type`` (TYPES), ``default``, ``description``, ``read_only`` and
    ``validation`` ((validator, args) pairs).
    """

    name: str
    type: str
    default: Any
    description: str = ""
    read_only: bool = False
    validation: tuple = ()

    def check(self, value: Any) -> str | None:
        """Why ``value`` is refused for this parameter, or None."""
        reason = _type_error(self.type, value)
        if reason is None:
            for validator, args in self.validation:
                reason = _check_validator(
                    validator, list(args), list(value) if _is_seq(value) else value
                )
                if reason is not None:
                    break
        return None if reason is None else f"{self.name} {reason}"

    def validation_text(self) -> str:
        """Return the validation as the schema writes it, e.g. ``bounds<0.1, 10>``."""
        out = []
        for validator, args in self.validation:
            out.append(f"{validator}<{', '.join(_plain(a) for a in args)}>")
        if self.read_only:
            out.append("read_only")
        return "; ".join(out)

    def bounds(self) -> tuple[float, float] | None:
        """(low, high) when the validation bounds the value on both sides (ROS descriptor)."""
        for validator, args in self.validation:
            if validator == "bounds":
                return float(args[0]), float(args[1])
        return None


@dataclass
class Schema:
    """The parameters of a node (or of a plugin), by dotted name."""

    namespace: str
    specs: dict[str, ParameterSpec] = field(default_factory=dict)

    # ------------------------------------------------------------ loading
    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], prefix: str = "") -> "Schema":
        """Return a schema from the parsed YAML: ``{namespace: {parameters...}}``.

        ``prefix`` is put before every name (a plugin's parameters under its prefix).
        """
        if not isinstance(mapping, Mapping) or len(mapping) != 1:
            raise SchemaError("a schema has one top-level key, its namespace")
        (namespace, body), = mapping.items()
        schema = cls(str(namespace))
        schema._walk(body, prefix.rstrip(".") + "." if prefix else "")
        return schema

    @classmethod
    def from_yaml(cls, text: str, prefix: str = "") -> "Schema":
        import yaml

        return cls.from_mapping(yaml.safe_load(text), prefix)

    @classmethod
    def load(cls, path, prefix: str = "") -> "Schema":
        with open(path, encoding="utf-8") as f:
            return cls.from_yaml(f.read(), prefix)

    def _walk(self, body: Mapping[str, Any], prefix: str) -> None:
        if not isinstance(body, Mapping):
            raise SchemaError(f"{prefix or self.namespace}: expected a mapping")
        for key, value in body.items():
            name = prefix + str(key)
            if isinstance(value, Mapping) and "type" in value:
                self.add(_spec(name, value))
            else:
                self._walk(value, name + ".")

    def add(self, spec: ParameterSpec) -> None:
        if spec.name in self.specs:
            raise SchemaError(f"parameter {spec.name} is declared twice")
        self.specs[spec.name] = spec

    def merged(self, *others: "Schema") -> "Schema":
        """Return this schema with the parameters of ``others``.

        A name in two of them is an error.
        """
        out = Schema(self.namespace, dict(self.specs))
        for other in others:
            for spec in other.specs.values():
                out.add(spec)
        return out

    # ------------------------------------------------------------ use
    def __contains__(self, name: str) -> bool:
        return name in self.specs

    def __iter__(self):
        return iter(self.specs.values())

    def defaults(self) -> dict[str, Any]:
        return {name: spec.default for name, spec in self.specs.items()}

    def check(self, name: str, value: Any) -> str | None:
        """Why ``value`` is refused for ``name`` (unknown names are refused too), or None."""
        spec = self.specs.get(name)
        if spec is None:
            return f"unknown parameter {name}"
        return spec.check(value)

    def check_all(self, values: Mapping[str, Any] | Iterable[tuple[str, Any]]) -> list[str]:
        """Return why each of ``values`` (name -> value) is refused; empty when all pass."""
        items = values.items() if isinstance(values, Mapping) else values
        return [r for r in (self.check(n, v) for n, v in items) if r is not None]

    def markdown_table(self) -> str:
        """Return the README's table of these parameters.

        Columns: name, type, default, validation, description.
        """
        lines = [
            "| parameter | type | default | validation | description |",
            "|---|---|---|---|---|",
        ]
        for spec in self.specs.values():
            default = _plain(spec.default)
            lines.append(f"| `{spec.name}` | {spec.type} | `{default}` | "
                         f"{spec.validation_text()} | {spec.description} |")
        return "\n".join(lines)


def _spec(name: str, raw: Mapping[str, Any]) -> ParameterSpec:
    unknown = set(raw) - LEAF_KEYS
    if unknown:
        raise SchemaError(f"{name}: unknown keys {sorted(unknown)}")
    kind = raw["type"]
    if kind not in TYPES:
        raise SchemaError(f"{name}: type must be one of {', '.join(TYPES)}, got {kind!r}")
    if "default_value" not in raw:
        raise SchemaError(f"{name}: default_value is required")
    validation = []
    for key, args in (raw.get("validation") or {}).items():
        if not (isinstance(key, str) and key.endswith("<>") and key[:-2] in VALIDATORS):
            raise SchemaError(
                f"{name}: unknown validator {key!r}; known: "
                f"{', '.join(v + '<>' for v in VALIDATORS)}"
            )
        validation.append((key[:-2], tuple(args if isinstance(args, list) else [args])))
    default = raw["default_value"]
    if kind == "double" and isinstance(default, int):
        default = float(default)
    if kind == "double_array" and isinstance(default, list):
        default = [float(v) for v in default]
    spec = ParameterSpec(name, kind, default, str(raw.get("description", "")).strip(),
                         bool(raw.get("read_only", False)), tuple(validation))
    reason = spec.check(default)
    if reason is not None:
        raise SchemaError(f"default_value of {reason}")
    return spec


def package_schema(package: str, name: str, prefix: str = "") -> Schema:
    """Return the schema ``<package>/parameters/<name>.yaml`` (installed as package data)."""
    from importlib import resources

    text = (
        resources.files(package).joinpath("parameters", f"{name}.yaml").read_text(encoding="utf-8")
    )
    return Schema.from_yaml(text, prefix)


# ------------------------------------------------------------ ROS side
def descriptor(spec: ParameterSpec):
    """Return the rcl_interfaces ParameterDescriptor of ``spec``.

    Description with the validation, range for ``bounds<>``, read_only.
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

    text = spec.validation_text()
    d = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                            additional_constraints=text)
    bounds = spec.bounds()
    if bounds is not None and spec.type == "double":
        d.floating_point_range = [
            FloatingPointRange(from_value=bounds[0], to_value=bounds[1], step=0.0)
        ]
    elif bounds is not None and spec.type == "int":
        d.integer_range = [
            IntegerRange(from_value=int(bounds[0]), to_value=int(bounds[1]), step=1)
        ]
    return d


def declare(node, schema: Schema) -> dict[str, Any]:
    """Declare every parameter of ``schema`` on ``node`` and return the values.

    Overrides from the command line or a params file apply; ValueError with every reason when an
    override fails the validation (the node then does not start).
    """
    from rclpy.parameter import Parameter

    for spec in schema:
        default = spec.default
        if spec.type.endswith("_array") and not default:
            # an empty list has no type for rclpy: declare it by its type
            default = {
                "bool_array": Parameter.Type.BOOL_ARRAY, "int_array": Parameter.Type.INTEGER_ARRAY,
                "double_array": Parameter.Type.DOUBLE_ARRAY,
                "string_array": Parameter.Type.STRING_ARRAY,
            }[spec.type]
        node.declare_parameter(spec.name, default, descriptor(spec))
    values = {spec.name: node.get_parameter(spec.name).value for spec in schema}
    problems = schema.check_all(values)
    if problems:
        raise ValueError(f"{node.get_name()}: invalid parameters: {'; '.join(problems)}")
    return values
