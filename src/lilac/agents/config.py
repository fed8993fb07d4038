"""Typed hyperparameter sets: every field carries a one-line help text, shown by ``lilac train --help``."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar, get_type_hints

C = TypeVar("C")


def hp(default: Any, help: str) -> Any:  # noqa: A002  (the field's help text)
    """A hyperparameter field with its help text."""
    if isinstance(default, (list, dict)):
        return dataclasses.field(default_factory=lambda: type(default)(default), metadata={"help": help})
    return dataclasses.field(default=default, metadata={"help": help})


#: ``torch.set_float32_matmul_precision`` values a run may ask for: float32 products, or products of
#: bfloat16-rounded inputs accumulated in float32 (AMX or AVX512-BF16 on CPUs that have them).
MATMUL_PRECISIONS = ("highest", "medium")
MATMUL_PRECISION_HELP = ("float32 matrix products: 'highest' (IEEE float32) or 'medium' (bfloat16-rounded "
                         "inputs, faster on CPUs with AMX; README, Update throughput)")


def check_matmul_precision(value: str) -> None:
    if value not in MATMUL_PRECISIONS:
        raise ValueError(f"matmul_precision must be one of {MATMUL_PRECISIONS}, got {value!r}")


def check_fields(config: Any, positive: tuple[str, ...] = (), non_negative: tuple[str, ...] = (),
                 unit: tuple[str, ...] = (), widths: tuple[str, ...] = (),
                 widths_or_empty: tuple[str, ...] = (),
                 choices: Mapping[str, Sequence[str]] | None = None) -> None:
    """Refuse a field outside its range with a message naming it, its value and what is allowed:
    ``positive`` and ``non_negative`` finite numbers, ``unit`` numbers in [0, 1], ``widths`` non-empty
    lists of positive layer widths (``widths_or_empty`` may also be [], no hidden layer), ``choices`` one
    of the values listed for the field. Every field declared ``int`` must hold a whole number: a float
    count (``prior_burn_in=1.0`` from Python or a hand-edited config) would otherwise pass here and fail
    only at the first update that slices by it."""
    for name, kind in field_types(type(config)).items():
        value = getattr(config, name)
        if kind is int and (not isinstance(value, int) or isinstance(value, bool)):
            raise ValueError(f"{name} must be a whole number, got {value!r}")
    def number(value: Any) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)

    def layer_widths(value: Any) -> bool:
        return isinstance(value, list) and all(isinstance(w, int) and not isinstance(w, bool) and w > 0
                                                for w in value)

    rules = [(positive, lambda v: number(v) and v > 0, "a positive number"),
             (non_negative, lambda v: number(v) and v >= 0, "a non-negative number"),
             (unit, lambda v: number(v) and 0 <= v <= 1, "a number between 0 and 1"),
             (widths, lambda v: layer_widths(v) and len(v) > 0,
              "a non-empty list of positive widths, e.g. [256, 256]"),
             (widths_or_empty, layer_widths, "a list of positive widths, e.g. [64], or [] for none")]
    for names, allowed, description in rules:
        for name in names:
            value = getattr(config, name)
            if not allowed(value):
                raise ValueError(f"{name} must be {description}, got {value!r}")
    for name, allowed_values in (choices or {}).items():
        if getattr(config, name) not in allowed_values:
            raise ValueError(f"{name} must be one of {tuple(allowed_values)}, got {getattr(config, name)!r}")


def field_help(config_cls: type) -> dict[str, str]:
    return {f.name: f.metadata.get("help", "") for f in dataclasses.fields(config_cls)}


def field_types(config_cls: type) -> dict[str, Any]:
    return get_type_hints(config_cls)


def parse_value(config_cls: type, name: str, text: str) -> Any:
    """Parse a command-line value for field ``name`` by its declared type."""
    kind = field_types(config_cls)[name]
    try:
        if kind is bool:
            lowered = text.lower()
            if lowered not in ("true", "false", "1", "0", "yes", "no"):
                raise ValueError
            return lowered in ("true", "1", "yes")
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        if kind is str:
            return text
        return json.loads(text)
    except ValueError:
        raise ValueError(f"--{name.replace('_', '-')} expects {getattr(kind, '__name__', kind)}, "
                         f"got {text!r}") from None


def with_overrides(config: C, overrides: Mapping[str, Any]) -> C:
    """A copy of ``config`` with some fields replaced; unknown names are refused."""
    names = {f.name for f in dataclasses.fields(config)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ValueError(f"unknown hyperparameter(s) {unknown} for {type(config).__name__}; "
                         f"allowed: {sorted(names)}")
    return dataclasses.replace(config, **overrides)


def to_dict(config: Any) -> dict[str, Any]:
    return dataclasses.asdict(config)
