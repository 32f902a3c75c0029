"""The package layout: no import cycles, and imports point one way along the data flow.

Every module under ``synth/`` is parsed with :mod:`ast`; *every* import statement counts,
wherever it stands (module level, inside a function, under ``if TYPE_CHECKING:``), because each
of them runs or could run. ``from synth.x import y`` depends on ``synth.x.y`` when that is a
module, else on ``synth.x``.
"""

from __future__ import annotations

import ast
import importlib.util
from pathlib import Path

import pytest

SYNTH = Path(__file__).resolve().parents[1] / "synth"

#: Stage packages in data-flow order, and what each may import besides the base modules.
#: rig -> scene -> render -> camera -> dataset -> train / studies / commands / bench; render
#: never imports camera, camera imports neither render nor scene.
ALLOWED: dict[str, set[str]] = {
    "rig": {"rig"},
    "scene": {"rig", "scene"},
    "render": {"rig", "scene", "render"},
    "camera": {"rig", "camera"},
    "config": {"rig", "scene", "render", "camera", "config"},
    "pipeline": {"rig", "scene", "render", "camera", "config", "pipeline"},
    "dataset": {"rig", "scene", "render", "camera", "config", "pipeline", "dataset"},
    "studies": {"rig", "scene", "render", "camera", "config", "pipeline", "dataset", "studies", "train"},
    "train": {"rig", "scene", "render", "camera", "config", "pipeline", "dataset", "train"},
    "fit": {"rig", "scene", "render", "camera", "config", "pipeline", "dataset", "fit"},
    "bench": {"rig", "scene", "render", "camera", "config", "pipeline", "dataset", "studies", "bench", "train", "fit"},
    "commands": {"rig", "scene", "render", "camera", "config", "pipeline", "dataset", "studies", "train", "commands",
                 "bench", "fit"},
    "cli": {"commands", "cli"},
}
#: Modules any stage may import (they import nothing but each other).
BASE = {"synth", "errors", "registry", "config_base", "limits", "io", "data"}
#: The typed configs of the stages: what synth/config.py may import (plain data, no implementation).
STAGE_CONFIG_MODULES = {"synth.rig.config", "synth.rig.lens", "synth.scene.config", "synth.render.config",
                        "synth.camera.config"}

#: The tree the layout issue asks for (package -> modules that must exist).
TREE = {
    "rig": {"config", "lens", "geometry", "pattern", "projector", "spectra"},
    "scene": {"config", "spec", "sampler", "layouts", "families", "materials", "textures", "lights", "meshes", "stats"},
    "render": {"config", "backend", "compile", "passes", "ground_truth"},
    "camera": {"config", "sensor", "isp", "ppn", "optics", "pipeline"},
    "dataset": {"writer", "sweep", "executors"},
    "studies": {"graycode"},
}
#: Round-one flat modules that moved; no shim may remain at these paths.
OLD_MODULES = (
    "scene_spec", "mitsuba_scene", "camera_pipeline", "ground_truth", "sensor", "isp", "ppn", "pattern",
    "spectra", "layouts", "families", "materials", "textures", "lights", "meshes", "scene_stats", "backend",
    "sweep", "executors", "graycode", "bench_sweep", "bench_scale", "bench_graycode",
)


def module_name(path: Path, root: Path = SYNTH) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def import_graph(root: Path = SYNTH) -> dict[str, set[str]]:
    """Module -> synth modules it imports (all import statements, any depth of the AST)."""
    paths = {module_name(p, root): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        is_pkg = path.name == "__init__.py"
        package = name if is_pkg else name.rpartition(".")[0]
        deps: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                subs = [f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in paths]
                targets = subs if subs and len(subs) == len(node.names) else [mod, *subs]
            else:
                continue
            for t in targets:
                # `import synth.a.b` binds synth.a.b; its closest known module is the dependency
                while t and t not in paths:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    deps.add(t)
        graph[name] = deps
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def stage_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "synth"


def test_cycle_finder_finds_a_planted_cycle():
    """The checker itself: a two-module loop, a three-module loop and a function-level import."""
    assert find_cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_import_graph_sees_function_level_and_type_checking_imports(tmp_path):
    pkg = tmp_path / "synth"
    (pkg / "scene").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "scene" / "__init__.py").write_text("")
    (pkg / "scene" / "spec.py").write_text("def f():\n    from synth.scene.sampler import g\n")
    (pkg / "scene" / "sampler.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import spec\n")
    g = import_graph(pkg)
    assert g["synth.scene.spec"] == {"synth.scene.sampler"}
    assert g["synth.scene.sampler"] == {"synth.scene.spec"}
    assert find_cycles(g) == [["synth.scene.sampler", "synth.scene.spec"]]


def test_no_import_cycles():
    cycles = find_cycles(import_graph())
    assert cycles == [], f"import cycles between synth modules: {cycles}"


def test_imports_point_one_way_along_the_flow():
    bad = []
    for mod, deps in sorted(import_graph().items()):
        stage = stage_of(mod)
        if stage in BASE:
            allowed = BASE
        else:
            assert stage in ALLOWED, f"{mod}: stage {stage!r} has no place in the layout table of this test"
            allowed = ALLOWED[stage] | BASE
        for d in sorted(deps):
            if stage_of(d) not in allowed:
                bad.append(f"{mod} -> {d}")
    assert bad == [], "imports against the data flow:\n" + "\n".join(bad)


def test_scene_data_never_imports_its_samplers():
    deps = import_graph()["synth.scene.spec"]
    for sampler in ("synth.scene.sampler", "synth.scene.layouts", "synth.scene.materials", "synth.scene.families"):
        assert sampler not in deps


@pytest.mark.parametrize("package", sorted(TREE))
def test_stage_packages_hold_their_modules(package):
    have = {p.stem for p in (SYNTH / package).glob("*.py")}
    assert TREE[package] <= have, f"synth/{package}/ lacks {sorted(TREE[package] - have)}"


@pytest.mark.parametrize("old", OLD_MODULES)
def test_no_shim_at_the_old_paths(old):
    assert not (SYNTH / f"{old}.py").exists()
    assert importlib.util.find_spec(f"synth.{old}") is None


def test_config_imports_only_the_stages_configs():
    """synth/config.py composes the stages' typed configs and imports no stage implementation."""
    deps = import_graph()["synth.config"]
    stage_deps = {d for d in deps if stage_of(d) not in BASE}
    assert stage_deps <= STAGE_CONFIG_MODULES, sorted(stage_deps - STAGE_CONFIG_MODULES)


def test_importing_the_config_imports_no_implementation():
    """At run time: importing synth.config (every config class defined, with its defaults as
    factories) imports none of the stages' implementations, and neither Mitsuba, colour-science,
    torch, trimesh nor OpenCV: the registries a config names are imported when a value is
    validated, by the command that loads a config."""
    import subprocess
    import sys

    code = ("import sys, synth.config as c; "
            "print(' '.join(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('synth', 'mitsuba', 'drjit', 'colour', 'torch', 'trimesh', 'cv2', 'scipy'))))")
    loaded = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                cwd=SYNTH.parent).stdout.split())
    heavy = {m for m in loaded if m.split(".")[0] in ("mitsuba", "drjit", "colour", "torch", "trimesh", "cv2")}
    assert not heavy, sorted(heavy)
    implementations = {"synth.camera.sensor", "synth.camera.isp", "synth.camera.ppn", "synth.camera.optics",
                       "synth.camera.pipeline", "synth.render.passes", "synth.render.compile", "synth.scene.sampler",
                       "synth.scene.meshes", "synth.scene.layouts", "synth.rig.projector", "synth.rig.pattern",
                       "synth.dataset.writer", "synth.pipeline"}
    assert not loaded & implementations, sorted(loaded & implementations)


def _cli_imports(path: Path) -> list[str]:
    """Every way ``path`` reaches ``synth.cli``: import statements, and calls of
    ``importlib.import_module``/``__import__``/``runpy.run_module``/``find_spec`` with a name
    that starts with ``synth.cli``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            names = [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Call):
            fn = node.func
            fname = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else ""
            if fname in ("import_module", "__import__", "run_module", "find_spec") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    names = [arg.value]
        found += [f"{path.name}:{node.lineno}: {n}" for n in names if n == "synth.cli" or n.startswith("synth.cli.")]
    return found


def test_no_module_re_enters_the_cli():
    """Only synth/cli.py and synth/commands/ may import synth.cli (library code calls library
    functions: generate_dataset, sweep_dataset, export_sceneflow, ...), by any means."""
    bad = []
    for path in sorted(SYNTH.rglob("*.py")):
        rel = path.relative_to(SYNTH)
        if rel.parts[0] == "commands" or rel == Path("cli.py"):
            continue
        bad += _cli_imports(path)
    assert bad == [], bad


def test_cli_import_finder_sees_every_form(tmp_path):
    f = tmp_path / "m.py"
    f.write_text("import synth.cli\nfrom synth.cli import main\nfrom synth import cli\n"
                 "import importlib\nimportlib.import_module('synth.cli')\n__import__('synth.cli')\n")
    lines = {int(x.split(":")[1]) for x in _cli_imports(f)}
    assert lines == {1, 2, 3, 5, 6}


def test_the_cli_starts_without_torch_mitsuba_or_colour_science():
    """`synth --version`, `synth --help` and every command's parser import none of torch, Mitsuba,
    Dr.Jit, colour-science, trimesh, OpenCV or Ray: the commands import them when they run."""
    import subprocess
    import sys

    code = ("import sys, synth.cli as c; p = c.build_parser(); "
            "print(' '.join(sorted({m.split('.')[0] for m in sys.modules})))")
    loaded = set(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                                cwd=SYNTH.parent).stdout.split())
    heavy = loaded & {"torch", "mitsuba", "drjit", "colour", "trimesh", "cv2", "ray", "scipy"}
    assert not heavy, sorted(heavy)
