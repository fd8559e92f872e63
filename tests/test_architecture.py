"""The package's structure, read from its source with ``ast``: imports run one way down the layers,
no module imports another in a circle (function-local imports included), nothing imports the CLI,
geometry and metrics stay pure array math, the core never imports plotting, and no object or module
keeps hidden state in ``__dict__`` or through ``global``."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ftm_jax"

#: Layer of each subpackage (lower is more basic). A module may import its own subpackage and lower
#: layers only; the two layer-5 packages (grasp, design) may not import each other.
LAYERS = {
    "ftm_jax.errors": 0, "ftm_jax.cache": 0, "ftm_jax.files": 0, "ftm_jax.compile_cache": 0,
    "ftm_jax.distributed": 1,
    "ftm_jax.geometry": 1,
    "ftm_jax.metrics": 2,
    "ftm_jax.hand": 3,
    "ftm_jax.maps": 4,
    "ftm_jax.grasp": 5, "ftm_jax.design": 5,
    "ftm_jax.io": 6,
    "ftm_jax.cli": 7,
}
#: Third-party modules that draw pictures: never imported outside ftm_jax.io and ftm_jax.cli.
PLOTTING = ("matplotlib", "plotly")
#: What pure array math must not import (simulators, files, pictures).
IMPURE = ("mujoco", "matplotlib", "plotly", "pathlib", "os", "tomllib", "zipfile", "json")


def _module_name(path: Path) -> str:
  rel = path.relative_to(PACKAGE.parent).with_suffix("")
  parts = list(rel.parts)
  if parts[-1] == "__init__":
    parts = parts[:-1]
  return ".".join(parts)


def _modules() -> dict[str, Path]:
  return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


MODULES = _modules()


def _resolve(target: str) -> str | None:
  """The ftm_jax module an imported dotted name refers to (the longest existing module prefix)."""
  parts = target.split(".")
  for k in range(len(parts), 0, -1):
    name = ".".join(parts[:k])
    if name in MODULES:
      return name
  return None


def _imports(path: Path):
  """``(imported dotted name, line, function-local)`` for every import in a file: for
  ``from a import b`` the submodule ``a.b`` when there is one, else ``a``."""
  tree = ast.parse(path.read_text(encoding="utf-8"))
  out = []

  def visit(node, local):
    for child in ast.iter_child_nodes(node):
      inner = local or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
      if isinstance(child, ast.Import):
        out.extend((a.name, child.lineno, local) for a in child.names)
      elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
        for a in child.names:
          sub = f"{child.module}.{a.name}"
          out.append((sub if sub in MODULES else child.module, child.lineno, local))
      visit(child, inner)
  visit(tree, False)
  return out


def _edges():
  """``(importer, imported module, line, function-local)`` over the package's own modules."""
  edges = []
  for name, path in MODULES.items():
    for target, line, local in _imports(path):
      mod = _resolve(target) if target.startswith("ftm_jax") else None
      if mod is not None and mod != name:
        edges.append((name, mod, line, local))
  return edges


def _layer(module: str) -> tuple[str, int] | None:
  for prefix, layer in sorted(LAYERS.items(), key=lambda kv: -len(kv[0])):
    if module == prefix or module.startswith(prefix + "."):
      return prefix, layer
  return None


def test_every_module_has_a_layer():
  missing = [m for m in MODULES if m != "ftm_jax" and _layer(m) is None]
  assert not missing, f"modules outside every layer: {missing}"


def test_imports_run_down_the_layers():
  bad = []
  for src, dst, line, _ in _edges():
    if src == "ftm_jax" or dst == "ftm_jax":  # the package face imports on first use, by name
      if dst == "ftm_jax" and src != "ftm_jax":
        bad.append(f"{src}:{line} imports the package face ftm_jax")
      continue
    (sp, sl), (dp, dl) = _layer(src), _layer(dst)
    if sp == dp:
      continue
    if dl >= sl:
      bad.append(f"{src}:{line} imports {dst} (layer {sp}={sl} -> {dp}={dl})")
  assert not bad, "imports that do not run down the layers:\n" + "\n".join(bad)


def test_no_import_cycles():
  graph: dict[str, set[str]] = {m: set() for m in MODULES}
  for src, dst, _, _ in _edges():
    if src != "ftm_jax":
      graph[src].add(dst)
  index, low, stack, on, cycles = {}, {}, [], set(), []

  def strong(v):  # Tarjan's strongly connected components
    index[v] = low[v] = len(index)
    stack.append(v)
    on.add(v)
    for w in graph[v]:
      if w not in index:
        strong(w)
        low[v] = min(low[v], low[w])
      elif w in on:
        low[v] = min(low[v], index[w])
    if low[v] == index[v]:
      comp = []
      while True:
        w = stack.pop()
        on.discard(w)
        comp.append(w)
        if w == v:
          break
      if len(comp) > 1:
        cycles.append(sorted(comp))

  for v in graph:
    if v not in index:
      strong(v)
  assert not cycles, f"import cycles: {cycles}"


def test_function_local_imports_only_where_documented():
  """Only the CLI imports package modules inside functions (so ``--help`` loads no JAX); nowhere
  else may a function-local import stand in for a module-level one (or hide a cycle)."""
  bad = [f"{src}:{line} imports {dst} inside a function" for src, dst, line, local in _edges()
         if local and not src.startswith("ftm_jax.cli")]
  assert not bad, "\n".join(bad)


def test_nothing_imports_the_cli():
  bad = [f"{src}:{line}" for src, dst, line, _ in _edges()
         if dst.startswith("ftm_jax.cli") and not src.startswith("ftm_jax.cli")]
  assert not bad, f"modules that import the CLI: {bad}"


@pytest.mark.parametrize("package", ["ftm_jax.geometry", "ftm_jax.metrics"])
def test_geometry_and_metrics_are_pure_array_math(package):
  bad = []
  for name, path in MODULES.items():
    if name == package or name.startswith(package + "."):
      for target, line, _ in _imports(path):
        if target.split(".")[0] in IMPURE:
          bad.append(f"{name}:{line} imports {target}")
        elif target.startswith("ftm_jax") and _resolve(target) not in (None,):
          dst = _resolve(target)
          if _layer(dst)[1] > LAYERS[package]:
            bad.append(f"{name}:{line} imports {dst}")
  assert not bad, "\n".join(bad)


def test_the_core_never_imports_plotting():
  bad = []
  for name, path in MODULES.items():
    if name.startswith(("ftm_jax.io", "ftm_jax.cli")):
      continue
    for target, line, _ in _imports(path):
      if target.split(".")[0] in PLOTTING:
        bad.append(f"{name}:{line} imports {target}")
  assert not bad, "\n".join(bad)


def test_no_hidden_state():
  """No object's ``__dict__`` written or read as a cache, no ``global`` rebinding: compiled programs
  live in the one explicit cache (ftm_jax.cache)."""
  bad = []
  for name, path in MODULES.items():
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
      if isinstance(node, ast.Attribute) and node.attr == "__dict__":
        bad.append(f"{name}:{node.lineno} uses __dict__")
      if isinstance(node, ast.Global):
        bad.append(f"{name}:{node.lineno} rebinds a module global ({', '.join(node.names)})")
  assert not bad, "\n".join(bad)


def test_the_checks_see_real_imports():
  """The reader is not vacuous: it finds the imports the layering rests on."""
  edges = {(s, d) for s, d, _, _ in _edges()}
  assert ("ftm_jax.metrics.front", "ftm_jax.metrics.lp_path") in edges
  assert ("ftm_jax.maps.build", "ftm_jax.maps.candidates") in edges
  assert ("ftm_jax.maps.candidates", "ftm_jax.hand.kinematics") in edges
  assert any(local for s, _, _, local in _edges() if s.startswith("ftm_jax.cli"))
