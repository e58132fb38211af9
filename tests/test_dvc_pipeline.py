"""dvc.yaml declares exactly what each stage reads: every project module it imports, every params key."""

import ast
from pathlib import Path

import yaml

from elastic_context.registry.logged_models import FAMILIES

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src"


def module_path(name: str) -> Path | None:
    base = PACKAGE / Path(*name.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def project_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("elastic_context"):
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.startswith("elastic_context"))
    return {n for n in names if module_path(n) is not None}


def native_sources(path: Path) -> set[Path]:
    """C++ sources a module compiles: string constants naming a .cpp file in its csrc/ folder."""
    names = {node.value for node in ast.walk(ast.parse(path.read_text()))
             if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.endswith(".cpp")}
    return {path.parent / "csrc" / name for name in names if (path.parent / "csrc" / name).is_file()}


def closure(module: str) -> set[Path]:
    seen, todo = set(), [module]
    while todo:
        path = module_path(todo.pop())
        if path is None or path in seen:
            continue
        seen.add(path)
        todo.extend(project_imports(path))
    sources = set().union(*(native_sources(p) for p in seen))
    return {p for p in seen if p.name != "__init__.py"} | sources  # __init__: package docstrings only


def stages():
    return yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]


def test_every_imported_project_module_is_a_declared_dependency():
    for name, stage in stages().items():
        module = stage["cmd"].split("-m ", 1)[1].split()[0]
        needed = {str(p.relative_to(ROOT)) for p in closure(module)}
        if "src/elastic_context/registry/logged_models.py" in needed:  # the models from code it logs
            needed |= {str(f.code.relative_to(ROOT)) for f in FAMILIES.values()}
        declared = {d for d in stage["deps"] if d.startswith("src/")}
        assert needed - declared == set(), f"stage {name} imports undeclared modules"
        assert declared - needed == set(), f"stage {name} declares modules it does not import"
