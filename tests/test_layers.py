"""The packages depend on each other in one direction only (every import, at any depth of a
module, counted): base <- model <- fast <- learn <- view <- sweep, cli; store below learn. A
change that makes a lower layer reach up fails here."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "grd_viz"
# what each package (or top-level module) may import from grd_viz
BASE = {"errors", "config", "envs", "process", "__init__", "__version__"}
ALLOWED = {
    "errors": set(), "process": set(),
    "__init__": {"learn"},  # the package's one facade, grd_viz.load_checkpoint, imported on use
    "config": {"errors"},
    "envs": {"errors", "config"},
    "model": BASE,
    "fast": BASE | {"model"},
    "store": BASE | {"model"},
    "learn": BASE | {"model", "fast", "store"},
    "view": BASE | {"model", "fast", "store", "learn", "view"},
    "sweep": BASE | {"model", "store", "learn", "view"},
    "cli": BASE | {"model", "fast", "store", "learn", "view", "sweep"},
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("grd_viz"):
            parts = node.module.split(".")
            if len(parts) == 1:  # from grd_viz import x
                out |= {a.name for a in node.names}
            else:
                out.add(parts[1])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[1] for a in node.names if a.name.startswith("grd_viz.")}
    return out


def test_every_import_goes_down_the_layers():
    bad = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        layer = rel.parts[0].removesuffix(".py")
        allowed = ALLOWED[layer] | {layer}
        for target in _imports(path):
            if target not in allowed:
                bad.append(f"{rel} imports grd_viz.{target}")
    assert not bad, "\n".join(bad)


def _third_party(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
    return out


def test_only_the_modules_that_log_to_rerun_import_it_and_the_library_never_imports_streamlit():
    loggers = {"view/live.py",
               "view/rerun_io.py"} | {f"view/replay/{m}.py" for m in ("run", "layout", "streams", "dynamics")}
    rerun, streamlit = [], []
    for path in sorted(ROOT.rglob("*.py")):
        rel, mods = path.relative_to(ROOT).as_posix(), _third_party(path)
        if "rerun" in mods and rel not in loggers:
            rerun.append(rel)
        if "streamlit" in mods:
            streamlit.append(rel)
    assert not rerun and not streamlit, (rerun, streamlit)
