"""Every node declares its parameters from one table: name -> default, description, read_only.

The table is a module-level constant of the node, so a package test can compare it with the
keys of the node's YAML files without starting ROS (rclpy ignores unknown YAML keys silently:
a misspelt key would never take effect).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Union

from rcl_interfaces.msg import ParameterDescriptor


@dataclass(frozen=True)
class Param:
    """One parameter: its default, what it means (units), and whether it is fixed once running.

    The default's type is the parameter's type; read_only: the node reads it at start-up only.
    """

    default: Any
    description: str
    read_only: bool = True


#: A table entry: a Param, or (default, description) for a read-only one.
Entry = Union[Param, tuple]


def as_param(entry: Entry) -> Param:
    """Return the Param of a table entry."""
    return entry if isinstance(entry, Param) else Param(*entry)


def declare_parameters(node: Any, table: Mapping[str, Entry]) -> dict[str, Any]:
    """Declare every parameter of `table` on `node` and return {name: value}.

    Each is declared with its description and read_only; the values returned are those the node
    was started with.

    A default that is an rclpy `Parameter.Type` makes the parameter required (no default
    value). ValueError names the parameter: one given with the wrong type, or a required one
    not given.
    """
    from rclpy.exceptions import ParameterException
    from rclpy.parameter import Parameter as RosParameter

    values = {}
    for name, entry in table.items():
        param = as_param(entry)
        descriptor = ParameterDescriptor(description=param.description, read_only=param.read_only)
        try:
            value = node.declare_parameter(name, param.default, descriptor).value
        except ParameterException as exc:
            raise ValueError(f'parameter {name}: {exc}') from None
        if value is None and isinstance(param.default, RosParameter.Type):
            raise ValueError(f'parameter {name} is required ({param.description})')
        values[name] = value
    return values


def yaml_keys(path: str | Path, node_name: str) -> set[str]:
    """Return the parameter names a ROS parameter YAML file gives node `node_name`.

    Those of its `/**` and `<node_name>` sections.
    """
    import yaml

    doc = yaml.safe_load(Path(path).read_text()) or {}
    keys: set[str] = set()
    for section in ('/**', node_name, f'/{node_name}'):
        keys |= set((doc.get(section) or {}).get('ros__parameters', {}))
    return keys


def undeclared(paths: Iterable[str | Path], node_name: str, table: Mapping[str, Entry]) -> set[str]:
    """Return the keys the YAML files give `node_name` that its table does not declare.

    use_sim_time is rclpy's own, so it is not counted.
    """
    given: set[str] = set()
    for path in paths:
        given |= yaml_keys(path, node_name)
    return given - set(table) - {'use_sim_time'}


def yaml_values(path: str | Path, node_name: str) -> dict[str, Any]:
    """Return the parameter values a ROS parameter YAML file gives node `node_name`.

    Those of `/**`, then of its own section.
    """
    import yaml

    doc = yaml.safe_load(Path(path).read_text()) or {}
    values: dict[str, Any] = {}
    for section in ('/**', node_name, f'/{node_name}'):
        values.update((doc.get(section) or {}).get('ros__parameters', {}))
    return values


def differing_defaults(
    path: str | Path, node_name: str, table: Mapping[str, Entry]
) -> dict[str, tuple[Any, Any]]:
    """Return {name: (file value, table default)} where the file's value is not the table's default.

    A package's own parameter file should repeat its defaults, so the node behaves the same without
    it.
    """
    out = {}
    for name, value in yaml_values(path, node_name).items():
        if name not in table:
            continue
        default = as_param(table[name]).default
        if isinstance(default, (list, tuple)) and isinstance(value, (list, tuple)):
            same = list(default) == list(value)
        else:
            same = value == default
        if not same:
            out[name] = (value, default)
    return out


def check_ranges(values: Mapping[str, Any], checks: Iterable[tuple[str, bool]]) -> None:
    """Raise ValueError naming the first parameter whose check is False, with its value.

    `checks`: (name, condition) pairs, e.g. ('rate', values['rate'] > 0).
    """
    for name, ok in checks:
        if not ok:
            raise ValueError(f'parameter {name} = {values[name]} is out of range')
