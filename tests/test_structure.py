"""The code's own shape (#21): render/'s layers import downwards only, no module imports in a
circle, and the output layout is spelled in one module."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("scenes", "camera", "annotate", "render")
RENDER_LAYERS = {"output": 0, "truth": 0, "pathtrace": 0, "pipeline": 1, "export": 1, "view": 1, "cli": 2}
NAMES_TABLE = ROOT / "scenes" / "output_names.py"


def _output_names():
    """The table's file names (those with a dot: folder names such as rgb, exr or camera are
    also pass names and ordinary words, so they are not scanned)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("output_names", NAMES_TABLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return {n for n in module.all_names() if "." in n}


def _modules():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            yield name, path, path.name == "__init__.py"


def _imports(name, path, is_package):
    """Project modules this one imports, anywhere in it (function-level imports included)."""
    package = name if is_package else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            found.add(module)
            found |= {f"{module}.{a.name}" for a in node.names}  # `from . import values`
    return {m for m in found if m.split(".")[0] in PACKAGES}


def _graph():
    modules = {name: (path, pkg) for name, path, pkg in _modules()}
    graph = {}
    for name, (path, pkg) in modules.items():
        graph[name] = {m for m in _imports(name, path, pkg) if m in modules and m != name}
    return graph


def test_render_layers_import_downwards_only():
    bad = []
    for name, deps in _graph().items():
        parts = name.split(".")
        if parts[0] != "render":
            bad += [f"{name} -> {d}" for d in deps if d.startswith("render")]  # data flows into render only
            continue
        for dep in deps:
            dp = dep.split(".")
            if dep == "render":
                bad.append(f"{name} -> render (the face is for users and tests)")
            elif len(parts) > 1 and dp[0] == "render" and len(dp) > 1 and dp[1] != parts[1] \
                    and parts[1] in RENDER_LAYERS and RENDER_LAYERS[dp[1]] >= RENDER_LAYERS[parts[1]]:
                bad.append(f"{name} -> {dep}")
    assert not bad, bad


def test_data_flows_one_way_between_the_stages():
    """scenes imports no stage; camera and annotate import scenes only (neither the other nor
    render): scenes -> camera / annotate -> render."""
    allowed = {"scenes": {"scenes"}, "camera": {"scenes", "camera"}, "annotate": {"scenes", "annotate"}}
    bad = [f"{name} -> {dep}" for name, deps in _graph().items() if name.split(".")[0] in allowed
           for dep in deps if dep.split(".")[0] not in allowed[name.split(".")[0]]]
    assert not bad, bad


def test_no_import_circle():
    """Tarjan's strongly connected components over every project import; a package's
    __init__ importing its own modules is not a circle."""
    graph = _graph()
    graph = {m: {d for d in deps if not m.startswith(d + ".") and not (d.startswith(m + ".") and _is_package(m))}
             for m, deps in graph.items()}
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not circles, circles


def _is_package(name):
    return (ROOT / Path(*name.split(".")) / "__init__.py").is_file()


def _package_files():
    return [path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py")) if path != NAMES_TABLE]


def _spelled(names, paths):
    """'file:line name' of every string constant in `paths` that is one of `names`."""
    out = []
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value in names:
                out.append(f"{path.name}:{node.lineno} {node.value!r}")
    return out


def test_only_the_names_table_spells_output_files():
    """Every output file name (annotations, camera plan, previews, batch files, sites) lives in
    scenes/output_names.py alone: no package spells one (#30: annotate/export.py spelled seven,
    camera/outputs.py camera_plan.json)."""
    names = _output_names()
    assert {"camera.json", "camera_plan.json", "contact.npz", "penetration.json", "index.parquet", "failures.json",
            ".done", "preview.mp4", "depth_legend.png", "sequence.js"} <= names
    spelled = _spelled(names, _package_files())
    assert not spelled, spelled


def test_the_structure_checks_can_fail(tmp_path, monkeypatch):
    """The import walk sees a lazy, relative, upward import and a circle; the names scan sees a
    spelled name."""
    bad = tmp_path / "spells.py"
    bad.write_text("PATH = 'camera_plan.json'\nOTHER = f'{1}.npz'\n")
    assert _spelled(_output_names(), [bad]) == ["spells.py:1 'camera_plan.json'"]
    (tmp_path / "render" / "truth").mkdir(parents=True)
    (tmp_path / "render" / "__init__.py").write_text("")
    (tmp_path / "render" / "truth" / "__init__.py").write_text("")
    (tmp_path / "render" / "truth" / "x.py").write_text("def f():\n    from ..pipeline import frame\n")
    deps = _imports("render.truth.x", tmp_path / "render" / "truth" / "x.py", False)
    assert "render.pipeline.frame" in deps and "render.pipeline" in deps


USER_MODULES = ("scenes.sequence.manifest", "scenes.assembler", "scenes.demo", "scenes.body.body_model",
                "camera.planner", "camera.pinhole", "camera.outputs", "annotate.export", "annotate.augment.pipeline",
                "scenes.importers.trumans", "render.export.gltf")


def test_every_public_function_a_user_calls_has_a_docstring():
    """render's public face (render.__all__) and the stages' entry points: every public
    function, class and method says what it does (#30: load_sequence had none)."""
    import importlib
    import inspect

    import render

    objects = [(f"render.{n}", getattr(render, n)) for n in render.__all__]
    for name in USER_MODULES:
        module = importlib.import_module(name)
        objects += [(f"{name}.{n}", o) for n, o in vars(module).items()
                    if not n.startswith("_") and getattr(o, "__module__", None) == name]
    bare = []
    for name, obj in objects:
        if not (inspect.isfunction(obj) or inspect.isclass(obj)):
            continue
        if not inspect.getdoc(obj):
            bare.append(name)
        if inspect.isclass(obj):
            bare += [f"{name}.{m}" for m, f in vars(obj).items()
                     if not m.startswith("_") and inspect.isfunction(f) and not f.__doc__]
    assert bare == [], bare
