"""The camera package is one room: it imports nothing from the stages downstream of it."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "coinvision" / "camera"
DOWNSTREAM = ("coinvision.normals", "coinvision.estimate", "coinvision.report",
              "coinvision.pipeline", "coinvision.batch", "coinvision.commands")


def test_camera_imports_nothing_downstream():
    bad = []
    for path in ROOT.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            bad += [f"{path.name}: {n}" for n in names if n.startswith(DOWNSTREAM)]
    assert not bad, bad


def test_no_camera_module_over_800_lines():
    long = {p.name: n for p in ROOT.glob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > 800}
    assert not long, long
