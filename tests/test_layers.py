"""No module imports upwards: numerics <- control <- simulate <- autopilot <- mavlink <- cli (docs/architecture.md).

Every ``import`` of a ``mavquad`` module anywhere in a file (functions and TYPE_CHECKING blocks
included) is read with ``ast`` and checked against the layer table below.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mavquad"

LAYERS: tuple[tuple[str, ...], ...] = (  # lowest first; a module may import its own layer and those below
    ("mavquad.state", "mavquad.params", "mavquad.frames", "mavquad.geo", "mavquad.clock", "mavquad.ulog",
     "mavquad.wind", "mavquad.estimator"),
    ("mavquad.models",),
    ("mavquad.control",),
    ("mavquad.simulate", "mavquad.inner_loop", "mavquad.closed_loop", "mavquad.batch", "mavquad.experiment",
     "mavquad.report", "mavquad.stability", "mavquad.stability_map", "mavquad.sweep"),
    ("mavquad.autopilot", "mavquad.sensors", "mavquad.sensor_noise", "mavquad.param_file"),
    ("mavquad.mavlink",),
    ("mavquad.view", "mavquad.vehicle_cli", "mavquad.demo", "mavquad.stability_cli", "mavquad.cli",
     "mavquad.__main__"),
)


def _layer(module: str) -> int:
    for i, prefixes in enumerate(LAYERS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return i
    raise AssertionError(f"{module} is in no layer: add it to LAYERS and docs/architecture.md")


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in found if m.startswith("mavquad.")}


def test_no_module_imports_a_higher_layer():
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        name = _module_name(path)
        if name == "mavquad":
            continue  # the package root re-exports the public API
        own = _layer(name)
        for target in _imports(path):
            try:
                layer = _layer(target)
            except AssertionError:
                continue  # "from mavquad.x import name": the name is not a module
            if layer > own:
                upward.append(f"{name} -> {target}")
    assert not upward, upward
