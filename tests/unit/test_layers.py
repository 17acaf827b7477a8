"""The package's layers, read from the imports of every module (function-level ones too).

Each module may import only from its own layer or the layers below it, so that the physics
never depends on a fit, a fit never on a report, and a new model effect touches the model
only. The layers, bottom up, are those of the README's "Architecture" section. Two modules sit
below their package: the parameter registry (``etid.model.registry``: names, units, domains),
which the data layer's rig reader validates against, and ``etid.cli_common``, the command-line
conventions every package's ``add_parser`` uses.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import etid

LAYERS: tuple[tuple[str, ...], ...] = (
    (
        "etid._version",
        "etid.errors",
        "etid.constants",
        "etid.paths",
        "etid._io",
        "etid._pool",
        "etid.cli_common",
    ),
    ("etid.data", "etid.model.registry"),
    ("etid.model",),
    ("etid.parameter_sets", "etid.simulate", "etid.demo", "etid.synthetic", "etid.trials"),
    ("etid.fitting",),
    ("etid.identify",),
    ("etid.analysis", "etid.diagnose"),
    ("etid.report",),
    ("etid.cli", "etid.tune", "etid.__main__"),
)
SRC = Path(etid.__file__).resolve().parent


def layer_of(module: str) -> int:
    """The layer of a module ``etid.a.b`` (its longest matching prefix)."""
    best = None
    for i, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and (
                best is None or len(name) > len(best[1])
            ):
                best = (i, name)
    if best is None:
        raise AssertionError(f"{module}: in no layer (add it to LAYERS and the README)")
    return best[0]


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every ``etid`` import in a file, at any depth."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("etid")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                target = f"{base}.{node.module}" if node.module else base
            else:
                target = node.module or ""
            if not target.startswith("etid"):
                continue
            if target == "etid":  # from etid import x: x is a module or a re-export
                for a in node.names:
                    sub = f"etid.{a.name}"
                    out.append(
                        (
                            node.lineno,
                            sub
                            if (SRC / a.name).exists() or (SRC / f"{a.name}.py").exists()
                            else "etid",
                        )
                    )
            else:
                out.append((node.lineno, target))
    return out


MODULES = sorted(p for p in SRC.rglob("*.py") if p.name != "__init__.py" or p.parent != SRC)


@pytest.mark.parametrize("path", MODULES, ids=lambda p: module_name(p))
def test_imports_go_down_the_layers(path: Path) -> None:
    me = module_name(path)
    mine = layer_of(me)
    bad = [
        f"line {line}: {me} (layer {mine}) imports {target} (layer {layer_of(target)})"
        for line, target in imports(path)
        if target == "etid" or layer_of(target) > mine
    ]
    assert not bad, "; ".join(bad)


def test_every_layer_exists_or_is_planned() -> None:
    """The layers name real packages (or the ones the issues plan)."""
    planned = {
        "etid.synthetic",
        "etid.identify",
        "etid.diagnose",
        "etid.tune",
        "etid.__main__",
    }
    for names in LAYERS:
        for name in names:
            rel = Path(*name.split(".")[1:])
            exists = (SRC / rel).is_dir() or (SRC / rel).with_suffix(".py").is_file()
            assert exists or name in planned, name


def test_the_physics_imports_no_backend() -> None:
    """The equations are written once: physics.py imports neither CasADi nor numba."""
    tree = ast.parse((SRC / "model" / "physics.py").read_text(encoding="utf-8"))
    names = {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    names |= {
        n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
    }
    assert not names & {"casadi", "numba"}
